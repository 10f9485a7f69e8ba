"""The viser 3-D scene: the only package that talks to viser.

Depends on :mod:`server.game` (sessions and their snapshots) and
:mod:`server.robot` (the MuJoCo geometry); the web app starts it.
"""
