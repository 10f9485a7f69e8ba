"""The simulated iCub: MuJoCo scene, Pinocchio inverse kinematics, CLP counter actions, a blink.

Frames (see docs/robot.md):
    scene      z up, x from the robot toward the actor, y to the actor's right (m);
               the MuJoCo world frame
    robot      the scene seen from the robot's side, R_z(π): x' = −x, y' = −y; the
               iCub URDF root frame (x backward, y to the robot's right), in which
               Pinocchio works and the counter action's CLP runs

Usage::

    robot = Robot(models=model_set, layout=SceneLayout.from_objects(lo, ro))
    robot.decide("L", "LO")     # blink, then the counter action
    for _ in range(300):
        robot.step()            # one 10-ms tick: CLP → IK → MuJoCo
    robot.actor_left()          # back to rest

Rendering lives in ``server.robot.render`` (imported on demand: it opens OpenGL).
"""

from server.robot.controller import (
    ARM_FOR_OBJECT,
    COUNTER_ACTIONS,
    ControllerConfig,
    CounterActionModels,
    SpringModels,
    counter_action,
    counter_goal,
)
from server.robot.ik import IKConfig, Kinematics
from server.robot.robot import PHASES, KinematicState, Robot
from server.robot.scene import SceneLayout, scene_model

__all__ = [
    "ARM_FOR_OBJECT",
    "COUNTER_ACTIONS",
    "PHASES",
    "ControllerConfig",
    "CounterActionModels",
    "IKConfig",
    "KinematicState",
    "Kinematics",
    "Robot",
    "SceneLayout",
    "SpringModels",
    "counter_action",
    "counter_goal",
    "scene_model",
]
