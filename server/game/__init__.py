"""The game: one table's cycle (:mod:`server.game.game`), its typed events
(:mod:`server.game.events`), the actors, the sessions and their threads, and
the recordings they replay (catalogue, uploads).

Depends on :mod:`server.robot` and :mod:`clp`; imports neither the web app nor viser.
"""
