"""Resolved-rate inverse kinematics of the iCub's hands (Pinocchio).

The Pinocchio model is built from the same patched URDF text as the MuJoCo
scene (legs fixed), so both have the same 20 joints; they are matched by name,
never by position (Pinocchio orders them depth-first: torso, left arm, neck,
right arm; MuJoCo puts the neck first). Positions are in the iCub root frame
(x backward, y to the robot's right, z up), which is also the robot's own frame
of the game.

One step maps a Cartesian hand velocity v to joint velocities of the chain
torso + arm (10 joints) by weighted damped least squares,

    q̇ = W Jᵀ (J W Jᵀ + λ² I)⁻¹ v + (I − W Jᵀ (J W Jᵀ + λ² I)⁻¹ J) k_p (q_rest − q),

then clamps the joints that would cross a limit (they move exactly to it and
the rest of the chain takes over their share of v) and scales q̇ uniformly so
that no joint exceeds its speed limit.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from server.robot.scene import HAND_FRAMES, SIDES, TORSO_JOINTS, arm_joints, icub_urdf_text

Array = NDArray[np.float64]


@dataclass(frozen=True)
class IKConfig:
    """Parameters of the resolved-rate step."""

    damping: float = 0.02
    """λ (m) of the damped least squares: bounds q̇ near singularities."""
    max_joint_speed: float = 2.0
    """Speed limit of every joint (rad/s); q̇ is scaled down uniformly above it."""
    limit_margin: float = float(np.deg2rad(2.0))
    """Commands stay this far (rad) inside the URDF joint limits."""
    posture_gain: float = 1.5
    """k_p (1/s) of the null-space pull towards the rest posture."""
    torso_weight: float = 0.3
    """Weight of the torso joints in W (arm joints have 1): the arm reaches, the
    torso helps."""

    def __post_init__(self) -> None:
        if not self.damping > 0:
            raise ValueError(f"damping must be > 0, got {self.damping}")
        if not self.max_joint_speed > 0:
            raise ValueError(f"max_joint_speed must be > 0, got {self.max_joint_speed}")
        if not self.limit_margin >= 0:
            raise ValueError(f"limit_margin must be >= 0, got {self.limit_margin}")
        if not self.posture_gain >= 0:
            raise ValueError(f"posture_gain must be >= 0, got {self.posture_gain}")
        if not 0 < self.torso_weight <= 1:
            raise ValueError(f"torso_weight must be in (0, 1], got {self.torso_weight}")


def resolved_rate(
    jacobian: Array,
    velocity: Array,
    q: Array,
    q_rest: Array,
    lower: Array,
    upper: Array,
    weights: Array,
    config: IKConfig,
    dt: float,
) -> Array:
    """Joint velocities of one chain for a Cartesian velocity (see the module docstring).

    Args:
        jacobian: translational Jacobian of the hand, shape (3, n).
        velocity: desired hand velocity, shape (3,), same axes as the Jacobian.
        q, q_rest: current and rest joint positions of the chain, shape (n,).
        lower, upper: joint limits, shape (n,) (the margin is applied here).
        weights: diagonal of W, shape (n,).
        dt: control period (s): a joint may not cross its limit within it.

    Returns:
        q̇, shape (n,), with q + q̇·dt inside the limits and |q̇| ≤ max_joint_speed.
    """
    lo = lower + config.limit_margin
    hi = upper - config.limit_margin
    free = np.ones(q.shape[0], dtype=bool)
    w = np.array(weights, dtype=float)
    p = config.posture_gain * (q_rest - q)
    v = np.asarray(velocity, dtype=float)
    clamped_qdot = np.zeros(q.shape[0])
    damping = config.damping**2 * np.eye(3)
    # A clamped joint leaves the solve by a zero weight (and posture term).
    for _ in range(q.shape[0]):
        JW = jacobian * w
        # q̇ = W Jᵀ A⁻¹ (v − J p) + p, one 3×3 solve.
        qdot = JW.T @ np.linalg.solve(JW @ jacobian.T + damping, v - jacobian @ p) + p
        qdot += clamped_qdot
        q_next = q + qdot * dt
        over = ((q_next > hi) | (q_next < lo)) & free
        if not over.any():
            break
        clamped_qdot[over] = (np.clip(q_next[over], lo[over], hi[over]) - q[over]) / dt
        v = v - jacobian[:, over] @ clamped_qdot[over]
        w[over] = 0.0
        p[over] = 0.0
        free[over] = False
    peak = float(np.abs(qdot).max()) / config.max_joint_speed
    if peak > 1.0:
        qdot = qdot / peak
    return qdot


class Kinematics:
    """Pinocchio kinematics of the iCub (legs fixed), in its root frame.

    Joint vectors handed in and out are in ``joint_names`` order, which callers
    choose (the MuJoCo actuator order in practice).
    """

    def __init__(self, joint_names: tuple[str, ...]) -> None:
        self.model = _pinocchio_model()
        self.data = self.model.createData()
        pin_names = tuple(self.model.names[1:])
        if sorted(pin_names) != sorted(joint_names):
            raise ValueError(
                f"joint names do not match the URDF's movable joints: {sorted(joint_names)} "
                f"vs {sorted(pin_names)}"
            )
        self.joint_names = tuple(joint_names)
        #: Index of each of ``joint_names`` in Pinocchio's q.
        self.pin_index = np.array(
            [self.model.idx_qs[self.model.getJointId(n)] for n in joint_names]
        )
        self.lower = self.model.lowerPositionLimit[self.pin_index].copy()
        self.upper = self.model.upperPositionLimit[self.pin_index].copy()
        self._hand_frame = {s: self.model.getFrameId(HAND_FRAMES[s]) for s in SIDES}
        position = {n: i for i, n in enumerate(joint_names)}
        #: Columns (indices into ``joint_names``) of each side's chain: torso + arm.
        self.chain = {
            s: np.array([position[n] for n in (*TORSO_JOINTS, *arm_joints(s))]) for s in SIDES
        }
        self._q = np.zeros(self.model.nq)

    def _pin_q(self, q: Array) -> Array:
        self._q[self.pin_index] = q
        return self._q

    def hand_position(self, q: Array, side: str) -> Array:
        """The hand point of ``side`` in the root frame, shape (3,)."""
        pin.framesForwardKinematics(self.model, self.data, self._pin_q(q))
        return self.data.oMf[self._hand_frame[side]].translation.copy()

    def hand_jacobian(self, q: Array, side: str) -> tuple[Array, Array]:
        """The hand point and its translational Jacobian over the chain of ``side``.

        Returns:
            (position shape (3,), Jacobian shape (3, 10)) in the root frame, the
            columns in ``chain[side]`` order.
        """
        frame = self._hand_frame[side]
        pq = self._pin_q(q)
        jac = pin.computeFrameJacobian(
            self.model, self.data, pq, frame, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        )
        position = self.data.oMf[frame].translation.copy()
        return position, jac[:3, self.pin_index[self.chain[side]]]

    def link_poses(self, q: Array, links: tuple[str, ...]) -> tuple[Array, Array]:
        """Poses of URDF links in the root frame: positions (n, 3) and wxyz (n, 4)."""
        pin.framesForwardKinematics(self.model, self.data, self._pin_q(q))
        positions = np.empty((len(links), 3))
        quats = np.empty((len(links), 4))
        for i, name in enumerate(links):
            pose = self.data.oMf[self.model.getFrameId(name)]
            positions[i] = pose.translation
            xyzw = pin.Quaternion(pose.rotation).coeffs()
            quats[i] = (xyzw[3], xyzw[0], xyzw[1], xyzw[2])
        return positions, quats


@functools.lru_cache(maxsize=1)
def _pinocchio_model() -> pin.Model:
    return pin.buildModelFromXML(icub_urdf_text(absolute_meshes=False))
