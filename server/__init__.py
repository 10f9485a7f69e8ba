"""The application layer: command line, game server, robot simulation.

`clp/` holds the math; everything that touches files, sockets, simulators or
web frameworks lives here.
"""
