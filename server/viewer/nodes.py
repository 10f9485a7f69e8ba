"""One browser's 3-D nodes: built once, then only their poses and props change.

Scene frame: z up, x from the robot toward the actor, metres. Drawn: the
iCub, posed link by link from MuJoCo (``server.viewer.meshes``; the eyelids
are links, so the blink shows), the objects' labels, the actor's wrist marker
and path, the eight hypotheses' mental simulations as curves in the colours of
their signal bars (``server.viewer.panel.hypothesis_colour``) whose width and
saturation follow their recognition signal — once Υ has decided, the decided
one thick with its goal enlarged and the others thin —, their goals, the
observed wrist trace with the decision moment marked on it, the robot's
counter action goal, the decision above iCub's head, and the drag handle (a sphere
around the marker that follows the pointer, ``server.viewer.camera.drag_target``).
:meth:`SceneNodes.update` maps a snapshot to them; its caller holds
``client.atomic()``.
"""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np
import viser
from numpy.typing import NDArray

from server.game.game import GameSnapshot
from server.viewer.meshes import cached_geometry
from server.viewer.panel import hypothesis_colour

Array = NDArray[np.float64]

_BACKGROUND = np.array([235.0, 235.0, 235.0])
#: Least share of its colour a curve keeps however weak its signal (so it reads as its bar).
_MIN_SATURATION = 0.35
_TRACE_COLOUR = (25, 25, 25)
_DECISION_COLOUR = (255, 196, 0)
_GOAL_RADIUS = 0.008
#: Where the dragged marker starts (and goes back to): on the actor's side, in front
#: of the left object (LO) at its height.
MARKER_START = (0.45, -0.15, 0.0)


def moved_links(
    last_positions: Array, last_wxyz: Array, positions: Array, wxyz: Array, atol: float = 1e-5
) -> NDArray[np.bool_]:
    """Which links moved: ``not (np.allclose(last_positions[i], positions[i], atol=atol) and
    np.allclose(last_wxyz[i], wxyz[i], atol=atol))`` for every link ``i``, in one pass.

    (A per-link ``np.allclose`` over the robot's 22 links took 4 ms a frame on a slow
    host, this 0.04 ms: time the game loop's thread would have waited for the GIL.)
    """
    rtol = 1e-5  # np.allclose's default
    still = (np.abs(positions - last_positions) <= atol + rtol * np.abs(positions)).all(axis=1)
    still &= (np.abs(wxyz - last_wxyz) <= atol + rtol * np.abs(wxyz)).all(axis=1)
    return np.logical_not(still)


def wrist_trace(observed: Array, max_points: int = 150) -> Array:
    """The observed wrist path as drawn: without repeated points (a still hand, or a
    dragged marker at rest, adds the same point at every tick), at most about
    ``max_points`` of them; shape (m, 3).

    Drawing only what changed keeps a page that renders in software from redrawing
    the scene at every frame while nothing moves.
    """
    if len(observed) < 2:
        return observed
    moved = np.any(np.abs(np.diff(observed, axis=0)) > 1e-6, axis=1)
    distinct = observed[np.concatenate([[True], moved])]
    return distinct[:: max(1, len(distinct) // max_points)]


#: The blink is drawn closed at least this long (s): MuJoCo's lids close for ~0.15 s,
#: shorter than a frame of a slow (software-rendered) browser.
BLINK_SHOWN_S = 0.5
_LIDS = ("l_eyelid", "r_eyelid")


def quat_multiply(a: Array, b: Array) -> Array:
    """Hamilton product of quaternions (wxyz), shape (4,)."""
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ]
    )


def quat_rotate(q: Array, v: Array) -> Array:
    """``v`` rotated by the unit quaternion ``q`` (wxyz), shape (3,)."""
    conj = q * np.array([1.0, -1.0, -1.0, -1.0])
    return quat_multiply(quat_multiply(q, np.concatenate([[0.0], v])), conj)[1:]


def relative_pose(parent: tuple[Array, Array], child: tuple[Array, Array]) -> tuple[Array, Array]:
    """``T_parent_child`` from two world poses (position, wxyz)."""
    conj = parent[1] * np.array([1.0, -1.0, -1.0, -1.0])
    return quat_rotate(conj, child[0] - parent[0]), quat_multiply(conj, child[1])


def compose_pose(parent: tuple[Array, Array], rel: tuple[Array, Array]) -> tuple[Array, Array]:
    """``T_world_child = T_world_parent · T_parent_child`` (position, wxyz)."""
    return parent[0] + quat_rotate(parent[1], rel[0]), quat_multiply(parent[1], rel[1])


def curve_styles(signals: Array, decided: int | None) -> list[tuple[float, float]]:
    """(saturation in [0, 1], thickness in px) of each hypothesis' curve.

    Before a decision both follow rs_i / max_j rs_j (eq. 12's signals relative to the
    best); after it the decided curve is drawn thick and saturated and the others
    thin at no more than half their colour.
    """
    top = float(np.max(signals)) if len(signals) else 0.0
    relative = np.asarray(signals, float) / top if top > 0 else np.zeros(len(signals))
    styles = []
    for i, r in enumerate(relative):
        saturation = _MIN_SATURATION + (1 - _MIN_SATURATION) * float(r)
        thickness = 1.5 + 5.5 * float(r)
        if decided is not None:
            if i == decided:
                saturation, thickness = 1.0, 9.0
            else:
                saturation, thickness = min(saturation, 0.5), min(thickness, 2.0)
        styles.append((saturation, thickness))
    return styles


def _link_position(snap: GameSnapshot, name: str) -> Array | None:
    names = snap.robot.link_names
    if name not in names:
        return None
    return snap.robot.link_positions[names.index(name)]


class SceneNodes:
    """The client-scoped nodes of one browser's scene.

    Args:
        client: the browser's viser client.
        model: the compiled MuJoCo scene of its game (the robot's geometry).
        labels: the hypotheses' labels, in the recognizer's order.
        objects: object name → scene position, shape (3,).
        goals: every hypothesis' goal, shape (n_hypotheses, 3).
    """

    def __init__(
        self,
        client: viser.ClientHandle,
        model: mujoco.MjModel,
        labels: tuple[str, ...],
        objects: dict[str, Array],
        goals: Array,
    ) -> None:
        scene = client.scene
        self.bodies: dict[str, Any] = {}
        for i, part in enumerate(cached_geometry(model)):
            if part.body not in self.bodies:
                self.bodies[part.body] = scene.add_frame(f"/robot/{part.body}", show_axes=False)
            scene.add_mesh_simple(
                f"/robot/{part.body}/part{i}",
                part.vertices,
                part.faces,
                color=part.colour,
                cast_shadow=False,
                receive_shadow=False,
            )
        for name, pos in objects.items():
            scene.add_label(
                f"/objects/{name}/label",
                name,
                position=tuple(pos + np.array([0.0, 0.0, 0.06])),
                font_screen_scale=1.2,
            )
        self.goal_nodes = []
        for label, goal in zip(labels, goals, strict=True):
            self.goal_nodes.append(
                scene.add_icosphere(
                    f"/hypotheses/{label}/goal",
                    radius=_GOAL_RADIUS,
                    color=hypothesis_colour(label),
                    position=tuple(goal),
                    cast_shadow=False,
                )
            )
        empty = np.zeros((1, 2, 3), dtype=np.float32)
        self.curves = [
            scene.add_line_segments(
                f"/hypotheses/{label}/rollout",
                points=empty,
                colors=hypothesis_colour(label),
                thickness=3.0,
                thickness_units="screen",
                visible=False,
            )
            for label in labels
        ]
        self.path = scene.add_line_segments(
            "/actor/path",
            points=empty,
            colors=_TRACE_COLOUR,
            thickness=4.0,
            thickness_units="screen",
            visible=False,
        )
        self.decision_mark = scene.add_icosphere(
            "/actor/decided_here",
            radius=0.014,
            color=_DECISION_COLOUR,
            visible=False,
            cast_shadow=False,
        )
        self.decision_mark_label = scene.add_label(
            "/actor/decided_here/label", "", position=(0.0, 0.0, 0.035), visible=False
        )
        self.winner_label = scene.add_label(
            "/hypotheses/winner", "", position=(0.0, 0.0, 0.0), visible=False
        )
        self.marker = scene.add_icosphere(
            "/actor/wrist", radius=0.02, color=(255, 160, 40), visible=False, cast_shadow=False
        )
        self.handle = scene.add_icosphere(
            "/actor/drag",
            radius=0.03,
            color=(255, 120, 0),
            opacity=0.55,
            position=MARKER_START,
            visible=False,
            cast_shadow=False,
        )
        self.robot_goal = scene.add_icosphere(
            "/robot_goal", radius=0.02, color=(40, 200, 90), wireframe=True, visible=False
        )
        self.decision_label = scene.add_label(
            "/decision", "", position=(-0.3, 0.0, 0.55), font_screen_scale=1.6, visible=False
        )
        # The link poses last sent, by the robot's link order (names, positions, wxyz).
        self._last_pose: tuple[tuple[str, ...], Array, Array] | None = None
        self._last_path: tuple[Any, ...] = ()
        self._last_curves: tuple[Any, ...] = ()
        # The most closed lids of the current blink, in the head's frame, and until when
        # (robot time) they are drawn so.
        self._closed_lids: dict[str, tuple[Array, Array]] = {}
        self._lids_open_at = -np.inf
        self._closed_amount = np.inf

    def blink_shown(self, snap: GameSnapshot) -> bool:
        """Whether the lids are drawn closed at ``snap`` (a blink, held for
        :data:`BLINK_SHOWN_S`)."""
        return snap.blinking or snap.t < self._lids_open_at

    def update(self, snap: GameSnapshot) -> None:
        """Pose and props from ``snap``; what did not change is not sent."""
        self._update_robot(snap)
        self._update_actor(snap)
        self._update_hypotheses(snap)
        self._update_decision(snap)

    def _hold_blink(self, snap: GameSnapshot, positions: Array, wxyz: Array) -> None:
        """Draw the lids as closed as they were in this blink until it has been shown long
        enough (the head may move meanwhile: the lids are kept in its frame)."""
        names = snap.robot.link_names
        if "head" not in names or not all(lid in names for lid in _LIDS):
            return
        h = names.index("head")
        head = (positions[h], wxyz[h])
        if snap.blinking:
            if snap.t >= self._lids_open_at:  # a new blink
                self._closed_amount = np.inf
            self._lids_open_at = max(self._lids_open_at, snap.t + BLINK_SHOWN_S)
            if snap.eyelid_open <= self._closed_amount:
                self._closed_amount = snap.eyelid_open
                for lid in _LIDS:
                    i = names.index(lid)
                    self._closed_lids[lid] = relative_pose(head, (positions[i], wxyz[i]))
        if snap.t < self._lids_open_at and self._closed_lids:
            for lid, rel in self._closed_lids.items():
                i = names.index(lid)
                positions[i], wxyz[i] = compose_pose(head, rel)

    def _update_robot(self, snap: GameSnapshot) -> None:
        state = snap.robot
        positions, wxyz = state.link_positions.copy(), state.link_wxyz.copy()
        self._hold_blink(snap, positions, wxyz)
        last = self._last_pose
        if last is None or last[0] != state.link_names:
            last = (state.link_names, positions.copy(), wxyz.copy())
            changed = np.ones(len(state.link_names), dtype=bool)
        else:
            changed = moved_links(last[1], last[2], positions, wxyz)
        self._last_pose = last
        for i in np.flatnonzero(changed):
            node = self.bodies.get(state.link_names[i])
            if node is None:
                continue
            node.position = positions[i]
            node.wxyz = wxyz[i]
            last[1][i] = positions[i]
            last[2][i] = wxyz[i]
        goal = snap.robot_goal
        self.robot_goal.visible = goal is not None
        if goal is not None:
            self.robot_goal.position = goal

    def _update_actor(self, snap: GameSnapshot) -> None:
        self.marker.visible = snap.wrist is not None
        if snap.wrist is not None:
            self.marker.position = snap.wrist
        path = wrist_trace(snap.observed)
        key = (path.tobytes(),)
        if key == self._last_path:
            return  # (a still hand adds a sample a tick, not a point to draw)
        self._last_path = key
        if len(path) >= 2:
            self.path.points = np.stack([path[:-1], path[1:]], axis=1).astype(np.float32)
            self.path.visible = True
        else:
            self.path.visible = False

    def _update_hypotheses(self, snap: GameSnapshot) -> None:
        rollouts = snap.rollouts
        decided = None if snap.decision is None else snap.decision.index
        key: tuple[Any, ...] = (
            len(rollouts),
            tuple(np.round(snap.signals, 3)),
            rollouts[:1].tobytes(),
            decided,
        )
        if len(rollouts) < 2:
            key = (0, (), 0, None)
        if key == self._last_curves:
            return
        self._last_curves = key
        self._update_goals(decided)
        if len(rollouts) < 2:
            for curve in self.curves:
                curve.visible = False
            self.winner_label.visible = False
            return
        pts = rollouts[:: max(1, len(rollouts) // 60)]
        if len(pts) < 2:
            pts = rollouts
        for i, (style, curve, label) in enumerate(
            zip(curve_styles(snap.signals, decided), self.curves, snap.labels, strict=True)
        ):
            saturation, thickness = style
            colour = np.asarray(hypothesis_colour(label), float)
            shade = saturation * colour + (1 - saturation) * _BACKGROUND
            p = pts[:, i, :]
            curve.points = np.stack([p[:-1], p[1:]], axis=1).astype(np.float32)
            # One colour per curve: viser draws per-vertex colour arrays washed out.
            curve.colors = np.round(shade).astype(np.uint8)
            curve.thickness = thickness
            curve.visible = True
        if decided is None:
            self.winner_label.visible = False
        else:
            self.winner_label.text = f"{snap.labels[decided]} (decided)"
            self.winner_label.position = pts[-1, decided] + np.array([0.0, 0.0, 0.03])
            self.winner_label.visible = True

    def _update_goals(self, decided: int | None) -> None:
        for i, node in enumerate(self.goal_nodes):
            node.scale = 2.2 if i == decided else 1.0

    def _update_decision(self, snap: GameSnapshot) -> None:
        d = snap.decision
        head = _link_position(snap, "head")
        if head is not None:
            self.decision_label.position = head + np.array([0.0, 0.0, 0.22])
        point = snap.decision_point
        self.decision_mark.visible = d is not None and point is not None
        self.decision_mark_label.visible = self.decision_mark.visible
        if d is not None and point is not None:
            self.decision_mark.position = point
            when = (
                ""
                if snap.decision_fraction is None
                else f" at {100 * snap.decision_fraction:.0f} %"
            )
            self.decision_mark_label.text = f"decided{when}"
        if d is None:
            self.decision_label.visible = False
            return
        text = f"{d.label}!"
        if snap.blinking:
            text += "  (blink)"
        self.decision_label.text = text
        self.decision_label.visible = True
