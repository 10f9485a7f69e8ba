"""Counter actions: which CLP the robot runs, where its goal is, and the hand's velocity.

The robot answers "action A on object X" (A named from the actor's side) by
bringing its hand to the side of X opposite to the side the actor approached.
It does so with one of the *learned* actions, executed in its own frame — the
scene seen from the robot's side, a 180° turn about z (x' = −x, y' = −y),
which is also the iCub root frame. Turning the learned goal offset of action
A' into the scene flips its y (and x) component but keeps z, so

    counter side of L (actor's left, −y)  is +y = the robot's left  → A' = L
    counter side of R (actor's right, +y) is −y = the robot's right → A' = R
    counter side of T (top, +z)           is −z                     → A' = B
    counter side of B (bottom, −z)        is +z                     → A' = T

and the goal is g = X + R_z(π) · goal_offset(A') in the scene frame.

Arm choice: the arm on the object's side of the robot. LO (the actor's left)
is on the robot's right, so the right arm acts on LO and the left arm on RO.

The CLP generates an acceleration of the hand from its *measured* position and
the commanded velocity (closed loop, §VII); the acceleration is integrated to
the Cartesian velocity that the inverse kinematics turns into joint commands,
as the paper does for iKin.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from clp.primitive import Forcing, Generator, PrimitiveConfig, no_forcing
from server.robot.ik import IKConfig

Array = NDArray[np.float64]

#: The learned action the robot executes (in its own frame) to counter each action.
COUNTER_ACTIONS: dict[str, str] = {"L": "L", "R": "R", "T": "B", "B": "T"}
#: Which of the robot's arms acts on each object.
ARM_FOR_OBJECT: dict[str, str] = {"LO": "right", "RO": "left"}
#: Rotation from the scene frame to the robot's own frame (its own inverse).
ROBOT_FROM_SCENE = np.diag([-1.0, -1.0, 1.0])


class CounterActionModels(Protocol):
    """What the robot needs of a learned model set (``clp.learning.ModelSet``)."""

    @property
    def actions(self) -> tuple[str, ...]:
        """Names of the learned actions."""
        ...

    @property
    def config(self) -> PrimitiveConfig:
        """Parameters of the primitives."""
        ...

    def goal_offset(self, action: str) -> Array:
        """Goal relative to the object's centre, in the demonstrations' frame, shape (3,)."""
        ...

    def forcing(self, action: str) -> Forcing:
        """The learned forcing term of ``action``."""
        ...


@dataclass(frozen=True)
class SpringModels:
    """Counter-action models without learned forcing: critically damped springs.

    Used when no learned model set is loaded (and in tests): goals 7 cm to the
    left, right, top and bottom of the object, f ≡ 0.
    """

    offset: float = 0.07
    """Distance (m) of each goal from the object's centre."""
    config: PrimitiveConfig = field(default_factory=PrimitiveConfig)
    """Parameters of the primitives."""

    @property
    def actions(self) -> tuple[str, ...]:
        return ("L", "R", "T", "B")

    def goal_offset(self, action: str) -> Array:
        direction = {"L": (0, -1, 0), "R": (0, 1, 0), "T": (0, 0, 1), "B": (0, 0, -1)}
        if action not in direction:
            raise ValueError(f"action must be one of {self.actions}, got {action!r}")
        return self.offset * np.asarray(direction[action], dtype=float)

    def forcing(self, action: str) -> Forcing:
        self.goal_offset(action)
        return no_forcing


def counter_action(action: str) -> str:
    """The learned action whose execution in the robot's frame counters ``action``."""
    if action not in COUNTER_ACTIONS:
        raise ValueError(f"action must be one of {tuple(COUNTER_ACTIONS)}, got {action!r}")
    return COUNTER_ACTIONS[action]


def counter_goal(models: CounterActionModels, action: str, object_position: Array) -> Array:
    """Scene-frame goal of the counter action: X + R_z(π) · goal_offset(A'), shape (3,)."""
    offset = np.asarray(models.goal_offset(counter_action(action)), dtype=float)
    return np.asarray(object_position, dtype=float) + ROBOT_FROM_SCENE @ offset


@dataclass(frozen=True)
class ControllerConfig:
    """Parameters of the game controller around the CLP."""

    dt: float = 0.01
    """Control period (s): the paper's 100-Hz loop."""
    substeps: int = 5
    """MuJoCo steps per control tick (2-ms physics)."""
    ik: IKConfig = field(default_factory=IKConfig)
    """The resolved-rate inverse kinematics."""
    max_hand_speed: float = 0.8
    """Bound (m/s) on the integrated Cartesian velocity command: keeps an
    ill-fitted forcing term from flinging the arm."""
    return_stiffness: float = 16.0
    """K (1/s²) of the joint-space spring that brings the robot back to rest."""
    return_damping: float = 8.0
    """D (1/s) of that spring (2√K: critically damped)."""
    rest_tolerance: float = 0.01
    """Largest joint error (rad) from the rest posture at which "returning" ends."""
    blink_duration: float = 0.15
    """Length (s) of a blink, from the lid starting to fall to it being open again."""
    lid_closing_time: float = 0.07
    """Time (s) for which the closed-lid target is held; the lid servo's lag
    makes the rest of the blink."""
    near_radius: float = 0.15
    """The actor's hand is at the objects when within this distance (m) of one."""
    leave_radius: float = 0.2
    """…and has left them when farther than this from both (hysteresis)."""
    unstable_speed: float = 500.0
    """Joint-space speed |q̇| (rad/s) above which the simulation is unstable
    (commands are ≤ 2 rad/s per joint; the lids peak at ~70 rad/s in a blink)."""

    def __post_init__(self) -> None:
        if not self.dt > 0:
            raise ValueError(f"dt must be > 0, got {self.dt}")
        if not self.substeps >= 1:
            raise ValueError(f"substeps must be >= 1, got {self.substeps}")
        if not self.max_hand_speed > 0:
            raise ValueError(f"max_hand_speed must be > 0, got {self.max_hand_speed}")
        if not (self.return_stiffness > 0 and self.return_damping > 0):
            raise ValueError(
                "return_stiffness and return_damping must be > 0, got "
                f"{self.return_stiffness} and {self.return_damping}"
            )
        if not self.rest_tolerance > 0:
            raise ValueError(f"rest_tolerance must be > 0, got {self.rest_tolerance}")
        if not 0 < self.lid_closing_time < self.blink_duration:
            raise ValueError(
                "lid_closing_time must be in (0, blink_duration), got "
                f"{self.lid_closing_time} and {self.blink_duration}"
            )
        if not 0 < self.near_radius < self.leave_radius:
            raise ValueError(
                "need 0 < near_radius < leave_radius, got "
                f"{self.near_radius} and {self.leave_radius}"
            )
        if not self.unstable_speed > 0:
            raise ValueError(f"unstable_speed must be > 0, got {self.unstable_speed}")


class CounterReach:
    """One counter action in progress, in the robot's own (root) frame.

    Attributes:
        action: the learned action executed (A').
        side: the arm, "left" or "right".
        goal: goal in the root frame, shape (3,).
        velocity: the commanded Cartesian velocity ∫ẍ dt, shape (3,).
    """

    def __init__(
        self,
        action: str,
        side: str,
        goal: Array,
        models: CounterActionModels,
        velocity: Array,
        max_speed: float,
    ) -> None:
        self.action = action
        self.side = side
        self.goal = np.asarray(goal, dtype=float).copy()
        self.generator = Generator(self.goal, models.forcing(action), models.config)
        self.velocity = np.asarray(velocity, dtype=float).copy()
        self.max_speed = max_speed

    @property
    def wf(self) -> float:
        """The CLP's weighting factor w_f."""
        return self.generator.wf

    def velocity_command(self, hand: Array, dt: float) -> Array:
        """Integrate the CLP's ẍ at the measured hand position, shape (3,) → (3,)."""
        a = self.generator.acceleration(hand, self.velocity, dt)
        v = self.velocity + a * dt
        speed = float(np.linalg.norm(v))
        if speed > self.max_speed:
            v = v * (self.max_speed / speed)
        self.velocity = v
        return v
