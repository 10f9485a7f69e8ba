"""The simulated iCub of the game: a 100-Hz loop of CLP → IK → MuJoCo, and a blink.

Phases:

    rest       holding the rest posture; waiting for a decision
    acting     blinked and running the counter action's CLP (the hand reaches
               its goal and stays there)
    returning  the actor's hand left the objects: a joint-space spring takes
               every joint back to rest, then ``rest`` again

A decision is taken in ``rest`` and ``returning`` (the reach then starts from
wherever the hand is) and ignored while ``acting``. The actor leaves either by
:meth:`Robot.actor_left` or when :meth:`Robot.update_actor` sees the wrist,
after being near an object, farther than ``leave_radius`` from both.

:meth:`Robot.fault` says, after a tick, whether the simulated state can go on
(finite, MuJoCo's instability warnings silent, joint speeds sane); its caller
resets the robot when it cannot (``server.game.game``).

Headless: nothing here needs a server or a display.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import NDArray

from server.robot.controller import (
    ARM_FOR_OBJECT,
    ROBOT_FROM_SCENE,
    ControllerConfig,
    CounterActionModels,
    CounterReach,
    SpringModels,
    counter_action,
    counter_goal,
)
from server.robot.ik import Kinematics, resolved_rate
from server.robot.scene import (
    HAND_SITES,
    LID_CLOSED,
    LID_JOINTS,
    OBJECT_NAMES,
    REST_POSTURE,
    ROBOT_JOINTS,
    ROOT_QUAT,
    SIDES,
    SceneLayout,
    rest_qpos,
    scene_model,
)

Array = NDArray[np.float64]

PHASES: tuple[str, ...] = ("rest", "acting", "returning")
#: Where the actor's wrist marker waits while the wrist is not seen (below the floor).
_UNSEEN = np.array([0.0, 0.0, -10.0])
#: MuJoCo's warnings that the simulation is unstable (it resets the data itself on
#: the first three, so the state looks fine afterwards: only the counter tells).
UNSTABLE_WARNINGS: tuple[mujoco.mjtWarning, ...] = (
    mujoco.mjtWarning.mjWARN_BADQPOS,
    mujoco.mjtWarning.mjWARN_BADQVEL,
    mujoco.mjtWarning.mjWARN_BADQACC,
    mujoco.mjtWarning.mjWARN_BADCTRL,
)


@dataclass(frozen=True)
class KinematicState:
    """The robot's pose for a 3-D viewer, at one instant.

    ``joint_names``/``joint_positions`` drive a URDF viewer of the same
    icub-models URDF (joints not listed, the legs, are at 0); ``link_*`` give
    the world (scene-frame) pose of every moving link directly.
    """

    time: float
    """Simulation time (s)."""
    joint_names: tuple[str, ...]
    """URDF joint names (and the two eyelid hinges, last)."""
    joint_positions: Array
    """Joint angles (rad), shape (n_joints,)."""
    link_names: tuple[str, ...]
    """Names of the links (MuJoCo bodies) below."""
    link_positions: Array
    """Link origins in the scene frame, shape (n_links, 3)."""
    link_wxyz: Array
    """Link orientations as quaternions (w, x, y, z), shape (n_links, 4)."""
    root_position: Array
    """Position of the URDF root link in the scene, shape (3,)."""
    root_wxyz: Array
    """Orientation of the URDF root link in the scene, shape (4,)."""
    eyelid_open: float
    """Open fraction of the eyelids, 1 open, 0 closed."""


class Robot:
    """The simulated iCub at the table, facing the actor.

    Args:
        models: the counter-action models (a learned ``ModelSet``); by default
            damped springs to goals 7 cm off the object.
        layout: object positions and placement; the robot stands behind the
            objects' midpoint.
        config: controller parameters.
        model: a compiled scene to share (by default the cached one for ``layout``).
    """

    def __init__(
        self,
        models: CounterActionModels | None = None,
        layout: SceneLayout | None = None,
        config: ControllerConfig | None = None,
        model: mujoco.MjModel | None = None,
    ) -> None:
        self.models: CounterActionModels = SpringModels() if models is None else models
        self.layout = SceneLayout() if layout is None else layout
        self.config = ControllerConfig() if config is None else config
        self.model = scene_model(self.layout) if model is None else model
        self.data = mujoco.MjData(self.model)
        self.kinematics = Kinematics(ROBOT_JOINTS)
        m = self.model
        self._qadr = np.array([m.joint(n).qposadr[0] for n in ROBOT_JOINTS])
        self._vadr = np.array([m.joint(n).dofadr[0] for n in ROBOT_JOINTS])
        self._act = np.array([m.actuator(n).id for n in ROBOT_JOINTS])
        self._lid_qadr = np.array([m.joint(n).qposadr[0] for n in LID_JOINTS])
        self._lid_act = np.array([m.actuator(n).id for n in LID_JOINTS])
        self._site = {s: m.site(HAND_SITES[s]).id for s in SIDES}
        self._mocap = m.body("actor_wrist").mocapid[0]
        self._table_geom = m.geom("table").id
        self._robot_bodies = self._robot_descendants()
        self._warning_stats = [self.data.warning[w] for w in UNSTABLE_WARNINGS]
        lower = m.jnt_range[[m.joint(n).id for n in ROBOT_JOINTS], 0]
        upper = m.jnt_range[[m.joint(n).id for n in ROBOT_JOINTS], 1]
        #: Joint limits (rad) of ``ROBOT_JOINTS`` as simulated, shape (20,).
        self.lower, self.upper = lower.copy(), upper.copy()
        if not (
            np.allclose(lower, self.kinematics.lower) and np.allclose(upper, self.kinematics.upper)
        ):
            raise ValueError("MuJoCo and Pinocchio disagree on the joint limits")
        #: Rest posture of ``ROBOT_JOINTS``, shape (20,).
        self.rest_posture = np.array([REST_POSTURE.get(n, 0.0) for n in ROBOT_JOINTS])
        kv = -m.actuator_biasprm[self._act, 2]
        kp = m.actuator_gainprm[self._act, 0]
        self._feedforward = (kv + m.dof_damping[self._vadr]) / kp
        # W of the IK: the chains are torso (3 joints) + arm (7).
        self._chain_weights = np.where(np.arange(10) < 3, self.config.ik.torso_weight, 1.0)
        if abs(self.config.substeps * m.opt.timestep - self.config.dt) > 1e-9:
            raise ValueError(
                f"substeps × timestep must equal dt, got {self.config.substeps} × "
                f"{m.opt.timestep} != {self.config.dt}"
            )
        self.reset()

    def _robot_descendants(self) -> NDArray[np.bool_]:
        m = self.model
        marked = np.zeros(m.nbody, dtype=bool)
        for n in ROBOT_JOINTS:
            marked[m.joint(n).bodyid[0]] = True
        for b in range(1, m.nbody):  # parents precede children
            if marked[m.body_parentid[b]]:
                marked[b] = True
        return marked

    # ---- state -------------------------------------------------------------------

    def reset(self, time: float = 0.0) -> None:
        """Back to the rest posture at t = ``time`` (s), eyes open, no decision."""
        mujoco.mj_resetData(self.model, self.data)
        self.data.time = time
        self.data.qpos[:] = rest_qpos(self.model)
        self.data.mocap_pos[self._mocap] = _UNSEEN
        self.q_command = self.rest_posture.copy()
        self.qdot_command = np.zeros_like(self.q_command)
        self.phase = "rest"
        self.reach: CounterReach | None = None
        self.decision: tuple[str, str] | None = None
        self._blink_start: float | None = None
        self._apply_commands()
        mujoco.mj_forward(self.model, self.data)
        self._actor_near = False
        self._actor_was_near = False
        self.max_table_penetration = 0.0
        self._warnings_seen = [w.number for w in self._warning_stats]

    def fault(self) -> str | None:
        """Why the simulated state cannot go on, or None if it can.

        A fault is a MuJoCo instability warning since the last call or reset
        (``UNSTABLE_WARNINGS``), a non-finite position, velocity or joint
        command, or a joint-space speed |q̇| above ``config.unstable_speed``.
        Cheap enough for every tick: three dot products and four counters.
        """
        d = self.data
        counts = [w.number for w in self._warning_stats]
        if counts != self._warnings_seen:
            changed = next(k for k, n in enumerate(counts) if n != self._warnings_seen[k])
            self._warnings_seen = counts
            info = int(self._warning_stats[changed].lastinfo)
            text = mujoco.mju_warningText(UNSTABLE_WARNINGS[changed], info)
            return f"MuJoCo warning: {text}"
        # Sums of squares: NaN and inf propagate, and they are cheaper than isfinite.
        speed_sq = float(d.qvel @ d.qvel)
        rest = float(d.qpos @ d.qpos) + float(self.q_command @ self.q_command)
        if speed_sq <= self.config.unstable_speed**2 and math.isfinite(rest):
            return None
        for name, x in (("qpos", d.qpos), ("qvel", d.qvel), ("joint command", self.q_command)):
            if not np.isfinite(x).all():
                return f"{name} not finite"
        if not speed_sq <= self.config.unstable_speed**2:
            speed = float(np.linalg.norm(d.qvel))
            return f"joint speed {speed:.3g} rad/s above {self.config.unstable_speed:g} rad/s"
        return None

    @property
    def time(self) -> float:
        """Simulation time (s)."""
        return float(self.data.time)

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Names of the controlled joints, the order of every joint vector here."""
        return ROBOT_JOINTS

    @property
    def joint_positions(self) -> Array:
        """Measured joint angles (rad), shape (20,)."""
        return self.data.qpos[self._qadr].copy()

    @property
    def joint_velocities(self) -> Array:
        """Measured joint velocities (rad/s), shape (20,)."""
        return self.data.qvel[self._vadr].copy()

    def hand_position(self, side: str) -> Array:
        """The hand point of ``side`` ("left"/"right") in the scene frame, shape (3,)."""
        return self.data.site_xpos[self._site[side]].copy()

    @property
    def hand_positions(self) -> dict[str, Array]:
        """Both hand points in the scene frame."""
        return {s: self.hand_position(s) for s in SIDES}

    @property
    def goal(self) -> Array | None:
        """Scene-frame goal of the current counter action, or None."""
        if self.reach is None:
            return None
        return self._to_scene(self.reach.goal)

    @property
    def acting_side(self) -> str | None:
        """The arm of the current counter action, or None."""
        return None if self.reach is None else self.reach.side

    @property
    def eyelid_open(self) -> float:
        """Open fraction of the eyelids (mean of both): 1 open, 0 closed."""
        closed = float(np.mean(self.data.qpos[self._lid_qadr])) / LID_CLOSED
        return float(np.clip(1.0 - closed, 0.0, 1.0))

    @property
    def blinking(self) -> bool:
        """Whether a blink is in progress."""
        return (
            self._blink_start is not None
            and self.time - self._blink_start < self.config.blink_duration
        )

    def table_penetration(self) -> float:
        """Deepest robot–table penetration (m) among the current contacts, ≥ 0."""
        d = self.data
        deepest = 0.0
        for i in range(d.ncon):
            c = d.contact[i]
            pair = (c.geom1, c.geom2)
            if self._table_geom not in pair:
                continue
            other = pair[1] if pair[0] == self._table_geom else pair[0]
            if self._robot_bodies[self.model.geom_bodyid[other]]:
                deepest = max(deepest, -float(c.dist))
        return deepest

    def kinematic_state(self) -> KinematicState:
        """The robot's joint angles and link poses, for a 3-D viewer."""
        m, d = self.model, self.data
        bodies = np.flatnonzero(self._robot_bodies)
        return KinematicState(
            time=self.time,
            joint_names=(*ROBOT_JOINTS, *LID_JOINTS),
            joint_positions=np.concatenate([self.joint_positions, d.qpos[self._lid_qadr]]),
            link_names=tuple(m.body(int(b)).name for b in bodies),
            link_positions=d.xpos[bodies].copy(),
            link_wxyz=d.xquat[bodies].copy(),
            root_position=self.layout.root_position,
            root_wxyz=ROOT_QUAT.copy(),
            eyelid_open=self.eyelid_open,
        )

    # ---- game events -----------------------------------------------------------

    def decide(self, action: str, obj: str) -> bool:
        """React to the recognized action ``action`` on object ``obj`` ("LO"/"RO").

        Blinks and starts the counter action. Returns False (and does nothing)
        while a counter action is already in progress.
        """
        if obj not in OBJECT_NAMES:
            raise ValueError(f"object must be one of {OBJECT_NAMES}, got {obj!r}")
        learned = counter_action(action)
        if learned not in self.models.actions:
            raise ValueError(f"the model set has no action {learned!r} (for {action!r})")
        if self.phase == "acting":
            return False
        side = ARM_FOR_OBJECT[obj]
        goal_scene = counter_goal(self.models, action, self.layout.object_position(obj))
        chain = self.kinematics.chain[side]
        _, jac = self.kinematics.hand_jacobian(self.q_command, side)
        velocity = jac @ self.qdot_command[chain]
        self.reach = CounterReach(
            learned,
            side,
            self._to_root(goal_scene),
            self.models,
            velocity,
            self.config.max_hand_speed,
        )
        self.decision = (action, obj)
        self.phase = "acting"
        self._blink_start = self.time
        self._actor_was_near = self._actor_near
        return True

    def blink(self) -> None:
        """Blink now (without acting)."""
        self._blink_start = self.time

    def actor_left(self) -> None:
        """The actor's hand left the objects: go back to rest."""
        if self.phase == "acting":
            self.phase = "returning"
            self.reach = None

    def update_actor(self, wrist: Array | None) -> None:
        """The actor's wrist in the scene frame, shape (3,), or None when not seen.

        Moves the wrist marker and detects the hand leaving the objects.
        """
        if wrist is None:
            self.data.mocap_pos[self._mocap] = _UNSEEN
            return
        wrist = np.asarray(wrist, dtype=float)
        self.data.mocap_pos[self._mocap] = wrist
        distance = min(
            float(np.linalg.norm(wrist - self.layout.object_position(o))) for o in OBJECT_NAMES
        )
        if distance < self.config.near_radius:
            self._actor_near = True
        elif distance > self.config.leave_radius:
            self._actor_near = False
        if self.phase == "acting":
            if self._actor_near:
                self._actor_was_near = True
            elif self._actor_was_near:
                self.actor_left()

    # ---- the control tick ------------------------------------------------------

    def step(self) -> None:
        """One control tick (``config.dt``): CLP → IK → joint commands → physics."""
        cfg = self.config
        dt = cfg.dt
        qdot = np.zeros_like(self.q_command)
        if self.phase == "acting" and self.reach is not None:
            side = self.reach.side
            chain = self.kinematics.chain[side]
            hand = self._to_root(self.hand_position(side))
            v = self.reach.velocity_command(hand, dt)
            _, jac = self.kinematics.hand_jacobian(self.q_command, side)
            qdot[chain] = resolved_rate(
                jac,
                v,
                self.q_command[chain],
                self.rest_posture[chain],
                self.lower[chain],
                self.upper[chain],
                self._chain_weights,
                cfg.ik,
                dt,
            )
        elif self.phase == "returning":
            error = self.rest_posture - self.q_command
            accel = cfg.return_stiffness * error - cfg.return_damping * self.qdot_command
            qdot = self.qdot_command + accel * dt
            peak = np.max(np.abs(qdot)) / cfg.ik.max_joint_speed
            if peak > 1.0:
                qdot = qdot / peak
            measured = np.abs(self.joint_positions - self.rest_posture).max()
            if np.abs(error).max() < cfg.rest_tolerance and measured < cfg.rest_tolerance:
                self.phase = "rest"
                self.decision = None
        margin = cfg.ik.limit_margin
        self.q_command = np.clip(
            self.q_command + qdot * dt, self.lower + margin, self.upper - margin
        )
        self.qdot_command = qdot
        self._apply_commands()
        mujoco.mj_step(self.model, self.data, nstep=cfg.substeps)
        self.max_table_penetration = max(self.max_table_penetration, self.table_penetration())

    def run(self, seconds: float) -> None:
        """Step for ``seconds`` of simulated time."""
        for _ in range(int(round(seconds / self.config.dt))):
            self.step()

    # ---- internals -------------------------------------------------------------

    def _apply_commands(self) -> None:
        self.data.ctrl[self._act] = self.q_command + self._feedforward * self.qdot_command
        closing = (
            self._blink_start is not None
            and self.time - self._blink_start < self.config.lid_closing_time
        )
        self.data.ctrl[self._lid_act] = LID_CLOSED if closing else 0.0

    def set_eyelids(self, open_fraction: float) -> None:
        """Put the lids at ``open_fraction`` at once (for stills; a blink overrides it)."""
        angle = (1.0 - float(np.clip(open_fraction, 0.0, 1.0))) * LID_CLOSED
        self.data.qpos[self._lid_qadr] = angle
        self.data.qvel[self.model.jnt_dofadr[[self.model.joint(n).id for n in LID_JOINTS]]] = 0.0
        self.data.ctrl[self._lid_act] = angle
        mujoco.mj_forward(self.model, self.data)

    def _to_root(self, p: Array) -> Array:
        return ROBOT_FROM_SCENE @ (np.asarray(p, dtype=float) - self.layout.root_position)

    def _to_scene(self, p: Array) -> Array:
        return ROBOT_FROM_SCENE @ np.asarray(p, dtype=float) + self.layout.root_position
