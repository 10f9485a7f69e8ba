"""The viser 3-D scene: the only package that talks to viser.

Depends on :mod:`server.game` (sessions, their snapshots and events) and on
MuJoCo for the robot's geometry; the web app starts it (:mod:`server.viewer.scene`).
"""
