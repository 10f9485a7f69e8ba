"""The 3-D scene (viser): the one module that talks to viser.

:class:`SceneServer` runs the viser server (its own thread and port, proxied
by the app at ``/viser``) and gives every browser that connects a game
session of its own and a :class:`ClientView`: the scene nodes and GUI of that
client only. A pusher thread maps each session's latest
:class:`~server.game.GameSnapshot` to the client's nodes at
``settings.scene_hz``, inside ``client.atomic()``; nodes are created once and
then only their ``position``/``wxyz``/props are updated (a link's pose only
when it moved, :func:`moved_links`).

What is drawn (scene frame: z up, x from the robot toward the actor, metres):
the iCub, posed link by link from MuJoCo (its visual meshes, decimated by
vertex clustering; the eyelids are links, so the blink shows), the table, the
objects on their stands, the actor's wrist marker and path, the eight
hypotheses' mental simulations as coloured curves whose width and colour fade
with their recognition signal, the hypotheses' goals, the robot's counter
action goal, and a label at the decision. The GUI panel holds the eight
signal bars, the status (phase, decision, blink, counter action), the score
and the actor's controls. The status element ``#clp-status`` carries its
facts as ``data-*`` attributes for tests.
"""

from __future__ import annotations

import html
import logging
import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np
import trimesh
import viser
from numpy.typing import NDArray

from clp.evaluation import Condition
from clp.recordings import Recording, parse_label
from server.game.actors import DragActor
from server.game.catalogue import UPLOADS, Catalogue, CatalogueEntry
from server.game.events import Blink, CycleEnded, DecisionMade, Error, GameEvent
from server.game.game import GameSnapshot
from server.game.sessions import Session, SessionManager, SessionsFull, log_tag
from server.game.uploads import UPLOAD_SPLIT, UploadStore
from server.settings import Settings

Array = NDArray[np.float64]

logger = logging.getLogger(__name__)

#: Colour of each action (actor's left, right, top, bottom); LO darker, RO lighter.
ACTION_COLOURS: dict[str, tuple[int, int, int]] = {
    "L": (31, 119, 180),
    "R": (214, 39, 40),
    "T": (44, 160, 44),
    "B": (148, 103, 189),
}
_BACKGROUND = np.array([235.0, 235.0, 235.0])
_MARKER_START = (0.45, 0.0, 0.12)
_CAMERA_POSITION = (0.95, 0.62, 0.42)
_CAMERA_LOOK_AT = (-0.12, 0.0, -0.02)


def hypothesis_colour(label: str) -> tuple[int, int, int]:
    """Colour of a hypothesis ``A(OBJ)``: the action's hue, lighter for RO."""
    action, obj = parse_label(label)
    base = np.array(ACTION_COLOURS.get(action, (120, 120, 120)), dtype=float)
    if obj == "RO":
        base = base + 0.4 * (255 - base)
    return tuple(int(c) for c in base)  # type: ignore[return-value]


def _hex(colour: tuple[int, int, int]) -> str:
    return "#{:02x}{:02x}{:02x}".format(*colour)


# ---- geometry from MuJoCo ------------------------------------------------------


@dataclass(frozen=True)
class MeshPart:
    """A coloured triangle mesh fixed to a MuJoCo body (vertices in the body frame)."""

    body: str
    """Body name; ``world`` for static parts (vertices then in the scene frame)."""
    vertices: NDArray[np.float32]
    faces: NDArray[np.uint32]
    colour: tuple[int, int, int]


def decimate(vertices: Array, faces: NDArray, cell: float) -> tuple[Array, NDArray]:
    """Vertex-clustering decimation: merge the vertices of every ``cell``-sized voxel.

    Returns:
        (vertices (k, 3), faces (m, 3)) with degenerate and repeated faces dropped.
    """
    keys = np.floor(vertices / cell).astype(np.int64)
    _, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    merged = np.zeros((counts.size, 3))
    np.add.at(merged, inverse, vertices)
    merged /= counts[:, None]
    f = inverse[faces]
    keep = (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])
    f = f[keep]
    _, first = np.unique(np.sort(f, axis=1), axis=0, return_index=True)
    return merged, f[np.sort(first)]


def _primitive(kind: int, size: Array) -> trimesh.Trimesh | None:
    g = mujoco.mjtGeom
    if kind == g.mjGEOM_SPHERE:
        return trimesh.creation.icosphere(subdivisions=2, radius=size[0])
    if kind == g.mjGEOM_ELLIPSOID:
        mesh = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
        mesh.apply_scale(size[:3])
        return mesh
    if kind == g.mjGEOM_BOX:
        return trimesh.creation.box(extents=2 * size[:3])
    if kind == g.mjGEOM_CYLINDER:
        return trimesh.creation.cylinder(radius=size[0], height=2 * size[1], sections=24)
    if kind == g.mjGEOM_CAPSULE:
        return trimesh.creation.capsule(radius=size[0], height=2 * size[1], count=(12, 12))
    return None


def scene_geometry(model: mujoco.MjModel, cell: float = 0.004) -> list[MeshPart]:
    """Visual geometry of a compiled scene, merged per body and colour.

    Geoms of groups 1 and 2 are drawn (group 0 are the robot's collision meshes),
    except planes and invisible geoms; meshes are decimated to ``cell`` (m).
    """
    parts: dict[tuple[str, tuple[int, int, int]], tuple[list[Array], list[NDArray]]] = {}
    for g in range(model.ngeom):
        if model.geom_group[g] not in (1, 2) or model.geom_rgba[g, 3] < 0.05:
            continue
        kind = int(model.geom_type[g])
        if kind == mujoco.mjtGeom.mjGEOM_MESH:
            m = model.geom_dataid[g]
            va, nv = model.mesh_vertadr[m], model.mesh_vertnum[m]
            fa, nf = model.mesh_faceadr[m], model.mesh_facenum[m]
            v = model.mesh_vert[va : va + nv].astype(float)
            f = model.mesh_face[fa : fa + nf].astype(np.int64)
            v, f = decimate(v, f, cell)
        else:
            prim = _primitive(kind, model.geom_size[g])
            if prim is None:
                continue
            v, f = np.asarray(prim.vertices, float), np.asarray(prim.faces, np.int64)
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, model.geom_quat[g])
        v = v @ rot.reshape(3, 3).T + model.geom_pos[g]
        body = model.body(int(model.geom_bodyid[g])).name
        colour = tuple(int(round(255 * c)) for c in model.geom_rgba[g, :3])
        vs, fs = parts.setdefault((body, colour), ([], []))  # type: ignore[arg-type]
        offset = sum(len(a) for a in vs)
        vs.append(v)
        fs.append(f + offset)
    return [
        MeshPart(
            body,
            np.concatenate(vs).astype(np.float32),
            np.concatenate(fs).astype(np.uint32),
            colour,
        )
        for (body, colour), (vs, fs) in parts.items()
    ]


_GEOMETRY_CACHE: dict[int, list[MeshPart]] = {}
_GEOMETRY_LOCK = threading.Lock()


def cached_geometry(model: mujoco.MjModel) -> list[MeshPart]:
    """:func:`scene_geometry`, computed once per compiled model."""
    with _GEOMETRY_LOCK:
        key = id(model)
        if key not in _GEOMETRY_CACHE:
            t0 = time.perf_counter()
            _GEOMETRY_CACHE[key] = scene_geometry(model)
            faces = sum(len(p.faces) for p in _GEOMETRY_CACHE[key])
            logger.info(
                "scene geometry: %d parts, %d faces in %.2f s",
                len(_GEOMETRY_CACHE[key]),
                faces,
                time.perf_counter() - t0,
            )
        return _GEOMETRY_CACHE[key]


# ---- one browser's view ----------------------------------------------------------


def _option(entry: CatalogueEntry) -> str:
    """The recording dropdown's text for an entry: its key, then its label if it has one."""
    return entry.key if entry.label is None else f"{entry.key} · {entry.label}"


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


class ClientView:
    """The scene and GUI of one viser client, bound to its game session."""

    def __init__(
        self,
        client: viser.ClientHandle,
        session: Session,
        catalogue: Catalogue,
        settings: Settings,
    ) -> None:
        self.client = client
        self.session = session
        self.catalogue = catalogue
        self.settings = settings
        self._events: deque[GameEvent] = deque(maxlen=1000)
        self._drag: DragActor | None = None
        self._blinks = 0
        self._last_html: dict[str, str] = {}
        # The link poses last sent, by the robot's link order (names, positions, wxyz).
        self._last_pose: tuple[tuple[str, ...], Array, Array] | None = None
        self._decision_shown_at: float | None = None
        self._last_path: tuple[Any, ...] = ()
        self._last_curves: tuple[Any, ...] = ()
        self._message = "Choose an actor and press Play (or drag the marker)."
        self._closed = False
        game = session.game
        self.labels = game.labels
        self._build_scene(game.robot.model)
        self._build_gui()
        self._unsubscribe = session.subscribe(self._events.append)

    # ---- construction ------------------------------------------------------------

    def _build_scene(self, model: mujoco.MjModel) -> None:
        scene = self.client.scene
        self.client.camera.position = _CAMERA_POSITION
        self.client.camera.look_at = _CAMERA_LOOK_AT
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
        game = self.session.game
        for name, pos in game.objects.items():
            scene.add_label(
                f"/objects/{name}/label",
                name,
                position=tuple(pos + np.array([0.0, 0.0, 0.06])),
                font_screen_scale=1.2,
            )
        self.goal_nodes = []
        for label, goal in zip(self.labels, game.goals, strict=True):
            self.goal_nodes.append(
                scene.add_icosphere(
                    f"/hypotheses/{label}/goal",
                    radius=0.008,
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
            for label in self.labels
        ]
        self.path = scene.add_line_segments(
            "/actor/path",
            points=empty,
            colors=(30, 30, 30),
            thickness=2.5,
            thickness_units="screen",
            visible=False,
        )
        self.marker = scene.add_icosphere(
            "/actor/wrist", radius=0.02, color=(255, 160, 40), visible=False, cast_shadow=False
        )
        self.gizmo = scene.add_transform_controls(
            "/actor/drag",
            scale=0.18,
            disable_rotations=True,
            depth_test=False,
            position=_MARKER_START,
            visible=False,
        )
        self.gizmo.on_update(self._on_drag)
        self.robot_goal = scene.add_icosphere(
            "/robot_goal", radius=0.02, color=(40, 200, 90), wireframe=True, visible=False
        )
        self.decision_label = scene.add_label(
            "/decision", "", position=(-0.3, 0.0, 0.55), font_screen_scale=1.6, visible=False
        )

    def _build_gui(self) -> None:
        gui = self.client.gui
        game = self.session.game
        gui.add_markdown(
            "**Closed Loop Primitives — the iCub game.** Reach one of the two objects "
            "from its left, right, top or bottom; iCub blinks when it has recognized "
            "what you do and answers on the opposite side of that object."
        )
        self.status_html = gui.add_html(self._status_html(None))
        self.signals_html = gui.add_html(self._signals_html(game.labels, None))
        self.score_html = gui.add_html(self._score_html(None))
        with gui.add_folder("Actor"):
            self.mode = gui.add_dropdown(
                "Actor", ("Mocap replay", "Drag the marker"), initial_value="Mocap replay"
            )
            self.mode.on_update(lambda _: self._on_mode())
            options = self._recording_options()
            self.recording = gui.add_dropdown("Recording", options, initial_value=options[0])
            self.recording.on_update(lambda _: self._show_remove())
            self.speed = gui.add_slider("Speed ×", min=0.5, max=2.0, step=0.1, initial_value=1.0)
            self.occlusion = gui.add_dropdown(
                "Occlusion", ("none", "begin", "middle", "end"), initial_value="none"
            )
            self.occluded = gui.add_slider(
                "Occluded %", min=0, max=80, step=5, initial_value=20, disabled=True
            )
            self.occlusion.on_update(
                lambda _: setattr(self.occluded, "disabled", self.occlusion.value == "none")
            )
            self.play = gui.add_button("Play", icon=viser.Icon.PLAYER_PLAY)
            self.play.on_click(lambda _: self._on_play())
            self.upload = gui.add_upload_button(
                "Upload a recording (.csv)", icon=viser.Icon.UPLOAD, mime_type=".csv,text/csv"
            )
            self.upload.on_upload(lambda _: self._on_upload())
            self.remove = gui.add_button(
                "Remove this upload", icon=viser.Icon.TRASH, color="red", visible=False
            )
            self.remove.on_click(lambda _: self._on_remove())
            self.marker_visible = gui.add_checkbox("Marker seen", initial_value=True, visible=False)
            self.marker_visible.on_update(lambda _: self._on_marker_visible())
            self.back = gui.add_button("Marker back to start", visible=False)
            self.back.on_click(lambda _: self._on_back())
            self.stop = gui.add_button("Stop (the actor leaves)", icon=viser.Icon.PLAYER_STOP)
            self.stop.on_click(lambda _: self._on_stop())
        with gui.add_folder("Recognizer", expand_by_default=False):
            self.threshold = gui.add_slider(
                "Υ (threshold)", min=1.5, max=10.0, step=0.5, initial_value=game.threshold
            )
            self.threshold.on_update(lambda _: self.session.set_threshold(self.threshold.value))
            reset = gui.add_button("Reset the score")
            reset.on_click(lambda _: self.session.reset_score())
            gui.add_markdown(
                "Each curve is one hypothesis' mental simulation from the first observed "
                "state; it thins and fades as its recognition signal drops. A decision "
                "is taken when the best signal exceeds Υ times the second best."
            )

    def _recording_options(self) -> tuple[str, ...]:
        listed = self.catalogue.ordered()
        uploaded = [e for e in listed if e.split == UPLOAD_SPLIT]
        entries = [e for e in listed if e.split == "test"] or [
            e for e in listed if e.split != UPLOAD_SPLIT
        ]
        options = [_option(e) for e in entries + uploaded]
        return tuple(options) or ("(no recordings found)",)

    # ---- callbacks (viser's threads) ---------------------------------------------

    def _recording_for(self, option: str) -> Recording:
        key = option.split(" · ")[0]
        return self.catalogue.get(key).read()

    def _on_play(self) -> None:
        try:
            self.mode.value = "Mocap replay"  # type: ignore[misc]
            recording = self._recording_for(self.recording.value)
            fraction = self.occluded.value / 100 if self.occlusion.value != "none" else 0.0
            condition = Condition(self.occlusion.value, fraction, float(self.speed.value))
            self.session.play(recording, condition)
            self._message = f"Replaying {recording.name}."
        except (ValueError, KeyError, OSError) as exc:
            self._message = f"Cannot play: {exc}"
            logger.warning("client %s: %s", self.client.client_id, self._message)

    def _on_upload(self) -> None:
        f = self.upload.value
        store = self.catalogue.uploads
        try:
            if not isinstance(store, UploadStore):
                raise ValueError("this server keeps no uploads")
            entry = store.save(f.name, f.content)
        except ValueError as exc:
            self._message = f"Upload refused: {exc}"
            return
        except OSError as exc:
            self._message = "Upload failed: the server could not store it."
            logger.error("client %s: storing upload %r: %s", self.client.client_id, f.name, exc)
            return
        self.recording.options = self._recording_options()
        self.recording.value = _option(entry)  # type: ignore[misc]
        self._message = f"Uploaded {f.name} as {entry.key}; press Play."
        self._show_remove()

    def _selected_upload(self) -> str | None:
        """The name of the selected recording if it is an upload, else None."""
        key = str(self.recording.value).split(" · ")[0]
        prefix = f"{UPLOADS}/"
        return key[len(prefix) :] if key.startswith(prefix) else None

    def _show_remove(self) -> None:
        dragging = self.mode.value == "Drag the marker"
        self.remove.visible = not dragging and self._selected_upload() is not None

    def _on_remove(self) -> None:
        name, store = self._selected_upload(), self.catalogue.uploads
        if name is None or not isinstance(store, UploadStore):
            return
        try:
            store.delete(name)
        except ValueError as exc:  # removed meanwhile (another browser, the API)
            self._message = f"Cannot remove: {exc}"
        except OSError as exc:
            self._message = "Removal failed: the server could not remove it."
            logger.error("client %s: removing upload %r: %s", self.client.client_id, name, exc)
            return
        else:
            self._message = f"Removed {UPLOADS}/{name}."
        options = self._recording_options()
        self.recording.options = options
        self.recording.value = options[0]  # type: ignore[misc]
        self._show_remove()

    def _on_mode(self) -> None:
        dragging = self.mode.value == "Drag the marker"
        for handle in (self.recording, self.speed, self.occlusion, self.occluded, self.play):
            handle.visible = not dragging
        self.upload.visible = not dragging
        self._show_remove()
        self.marker_visible.visible = dragging
        self.back.visible = dragging
        self.gizmo.visible = dragging
        if dragging:
            self._drag = self.session.drag(np.asarray(self.gizmo.position))
            self._message = "Drag the orange marker's arrows toward an object's side."
        else:
            self._drag = None
            self.session.stop_actor()

    def _on_drag(self, _: Any) -> None:
        if self._drag is not None:
            self._drag.move(np.asarray(self.gizmo.position))
            self.session.touch()

    def _on_marker_visible(self) -> None:
        if self._drag is not None:
            self._drag.set_visible(self.marker_visible.value)

    def _on_back(self) -> None:
        self.gizmo.position = _MARKER_START
        if self._drag is not None:
            self._drag.move(np.asarray(_MARKER_START))

    def _on_stop(self) -> None:
        self.session.stop_actor()
        self._message = "Stopped."

    # ---- rendering (the pusher thread) -------------------------------------------

    def render(self) -> None:
        """Push the session's latest state to this client."""
        if self._closed:
            return
        snap = self.session.snapshot()
        if snap is None:
            return
        for event in self._drain():
            self._on_event(event)
        with self.client.atomic():
            self._render_robot(snap)
            self._render_actor(snap)
            self._render_hypotheses(snap)
            self._render_decision(snap)
        self._set_html(self.status_html, "status", self._status_html(snap))
        self._set_html(self.signals_html, "signals", self._signals_html(snap.labels, snap))
        self._set_html(self.score_html, "score", self._score_html(snap))

    def _drain(self) -> list[GameEvent]:
        out = []
        while self._events:
            out.append(self._events.popleft())
        return out

    def _on_event(self, event: GameEvent) -> None:
        if isinstance(event, Blink):
            self._blinks += 1
        elif isinstance(event, DecisionMade):
            self._decision_shown_at = time.monotonic()
        elif isinstance(event, CycleEnded):
            verdict = "right" if event.correct else "wrong"
            if event.decision is None:
                verdict = "undecided"
            elif event.late:
                verdict = "late: decided after the reach had ended"
            self._message = (
                f"Cycle {event.index}: you did {event.truth}, iCub recognized "
                f"{event.decision or 'nothing'} — {verdict}."
            )
        elif isinstance(event, Error):
            self._message = f"Error: {event.message}"

    def _render_robot(self, snap: GameSnapshot) -> None:
        state = snap.robot
        positions, wxyz = state.link_positions, state.link_wxyz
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

    def _render_actor(self, snap: GameSnapshot) -> None:
        self.marker.visible = snap.wrist is not None
        if snap.wrist is not None:
            self.marker.position = snap.wrist
        path = snap.observed[:: max(1, len(snap.observed) // 80)]
        key = (len(snap.observed), snap.t if len(path) < 2 else float(path[-1, 0]))
        if key == self._last_path:
            return
        self._last_path = key
        if len(path) >= 2:
            self.path.points = np.stack([path[:-1], path[1:]], axis=1).astype(np.float32)
            self.path.visible = True
        else:
            self.path.visible = False

    def _render_hypotheses(self, snap: GameSnapshot) -> None:
        rollouts = snap.rollouts
        key: tuple[Any, ...] = (
            len(rollouts),
            tuple(np.round(snap.signals, 3)),
            rollouts[:1].tobytes(),
        )
        if len(rollouts) < 2:
            key = (0, (), 0)
        if key == self._last_curves:
            return
        self._last_curves = key
        if len(rollouts) < 2:
            for curve in self.curves:
                curve.visible = False
            return
        pts = rollouts[:: max(1, len(rollouts) // 60)]
        if len(pts) < 2:
            pts = rollouts
        top = float(snap.signals.max()) or 1.0
        for i, (curve, label) in enumerate(zip(self.curves, snap.labels, strict=True)):
            strength = float(snap.signals[i]) / top
            colour = np.asarray(hypothesis_colour(label), float)
            faded = strength * colour + (1 - strength) * _BACKGROUND
            p = pts[:, i, :]
            curve.points = np.stack([p[:-1], p[1:]], axis=1).astype(np.float32)
            curve.colors = np.broadcast_to(faded.astype(np.uint8), (len(p) - 1, 2, 3)).copy()
            curve.thickness = 1.0 + 5.0 * strength
            curve.visible = True

    def _render_decision(self, snap: GameSnapshot) -> None:
        d = snap.decision
        head = self._link_position(snap, "head")
        if head is not None:
            self.decision_label.position = head + np.array([0.0, 0.0, 0.22])
        if d is None:
            self.decision_label.visible = False
            return
        text = f"{d.label}!"
        if snap.blinking:
            text += "  (blink)"
        self.decision_label.text = text
        self.decision_label.visible = True

    @staticmethod
    def _link_position(snap: GameSnapshot, name: str) -> Array | None:
        names = snap.robot.link_names
        if name not in names:
            return None
        return snap.robot.link_positions[names.index(name)]

    def _set_html(self, handle: Any, key: str, content: str) -> None:
        if self._last_html.get(key) != content:
            handle.content = content
            self._last_html[key] = content

    # ---- HTML ----------------------------------------------------------------------

    def _status_html(self, snap: GameSnapshot | None) -> str:
        attrs: dict[str, Any] = {
            "session": self.session.id,
            "phase": "waiting" if snap is None else snap.phase,
            "robot-phase": "rest" if snap is None else snap.robot_phase,
            "blinks": self._blinks,
            "cycles": 0 if snap is None else snap.cycles,
            "actor": self.session.actor.kind,
            "decision": "",
            "last-truth": "",
            "last-decision": "",
            "last-correct": "",
        }
        lines = []
        if snap is not None:
            lines.append(
                f"<b>Phase</b>: {snap.phase} · <b>iCub</b>: {snap.robot_phase}"
                + (" · <b>blink!</b>" if snap.blinking else "")
            )
            if snap.decision is not None:
                d = snap.decision
                attrs["decision"] = d.label
                when = (
                    ""
                    if snap.decision_fraction is None
                    else f" at {100 * snap.decision_fraction:.0f} % of the movement"
                )
                lines.append(f"<b>Decision</b>: {html.escape(d.label)}{when}")
            last = snap.last_cycle
            if last is not None:
                attrs["last-truth"] = last.truth or ""
                attrs["last-decision"] = last.decision or ""
                attrs["last-correct"] = "true" if last.correct else "false"
                counter = (
                    f"; iCub answered with {last.counter_action} ({last.arm} arm)"
                    if last.counter_action
                    else ""
                )
                lines.append(
                    f"<b>Last</b>: {html.escape(last.name)} — truth {last.truth}, "
                    f"decision {last.decision or 'none'}{counter}"
                )
        lines.append(html.escape(self._message))
        data = " ".join(f'data-{k}="{html.escape(str(v))}"' for k, v in attrs.items())
        body = "<br>".join(lines)
        return f'<div id="clp-status" {data} style="font-size:0.85em;line-height:1.4">{body}</div>'

    @staticmethod
    def _signals_html(labels: tuple[str, ...], snap: GameSnapshot | None) -> str:
        signals = np.full(len(labels), 1 / len(labels)) if snap is None else snap.signals
        decided = None if snap is None or snap.decision is None else snap.decision.label
        rows = []
        for label, s in zip(labels, signals, strict=True):
            colour = _hex(hypothesis_colour(label))
            weight = "bold" if label == decided else "normal"
            rows.append(
                f'<div data-label="{label}" data-signal="{s:.4f}" style="display:flex;'
                f'align-items:center;gap:6px;font-size:0.8em;font-weight:{weight}">'
                f'<span style="width:44px">{label}</span>'
                f'<div style="flex:1;background:#e6e6e6;height:9px;border-radius:3px">'
                f'<div style="width:{100 * s:.1f}%;background:{colour};height:100%;'
                f'border-radius:3px"></div></div>'
                f'<span style="width:36px;text-align:right">{s:.2f}</span></div>'
            )
        return '<div id="clp-signals">' + "".join(rows) + "</div>"

    @staticmethod
    def _score_html(snap: GameSnapshot | None) -> str:
        score = {} if snap is None else snap.score
        right, wrong = score.get("right", 0), score.get("wrong", 0)
        undecided, late = score.get("undecided", 0), score.get("late", 0)
        mean = score.get("mean_decision_percent")
        when = "—" if mean is None else f"{mean:.0f} %"
        return (
            f'<div id="clp-score" data-right="{right}" data-wrong="{wrong}" '
            f'data-late="{late}" data-undecided="{undecided}" style="font-size:0.85em">'
            f"<b>Score</b>: {right} right · {wrong} wrong · {late} late · {undecided} undecided · "
            f"decided at {when} of the movement on average</div>"
        )

    def close(self, reason: str, notify: bool = True) -> None:
        """The session ended: stop rendering and (if the page is still there) say so."""
        if self._closed:
            return
        self._closed = True
        self._unsubscribe()
        if not notify:
            return
        try:
            self.client.gui.add_markdown(
                f"**This game has ended** ({html.escape(reason)}). Reload the page to play again."
            )
        except Exception:
            logger.debug("client %s already gone", self.client.client_id)


# ---- the server ------------------------------------------------------------------


class SceneServer:
    """The viser server: a session and a view per connected browser."""

    def __init__(self, settings: Settings, sessions: SessionManager, catalogue: Catalogue) -> None:
        self.settings = settings
        self.sessions = sessions
        self.catalogue = catalogue
        self.server: viser.ViserServer | None = None
        self._views: dict[int, ClientView] = {}
        # Clients whose view is being built, and those of them that left meanwhile
        # (viser may run a client's disconnect while its connect is still busy).
        self._connecting: set[int] = set()
        self._left_early: set[int] = set()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._pusher: threading.Thread | None = None
        self.render_seconds: deque[float] = deque(maxlen=10_000)
        sessions.on_close(self._session_closed)

    def start(self) -> None:
        """Start viser (its own thread) and the pusher thread."""
        server = viser.ViserServer(
            host=self.settings.viser_host, port=self.settings.viser_port, verbose=False
        )
        server.gui.configure_theme(control_width="large", show_logo=False, show_share_button=False)
        server.gui.main_panel.dock_right()
        server.viewer.scene.set_up_direction("+z")
        server.viewer.scene.add_grid(
            "/floor", width=3.0, height=3.0, cell_size=0.25, position=(0, 0, -0.7)
        )
        server.on_client_connect(self._connect)
        server.on_client_disconnect(self._disconnect)
        self.server = server
        self._pusher = threading.Thread(target=self._push, name="scene-pusher", daemon=True)
        self._pusher.start()
        logger.info("viser listening on %s:%d", self.settings.viser_host, self.port)

    @property
    def port(self) -> int:
        """The port viser actually bound (it moves on if the asked one is taken)."""
        if self.server is None:
            raise RuntimeError("the scene server is not started")
        return self.server.get_port()

    def stop(self) -> None:
        """Stop the pusher and viser."""
        self._stop.set()
        if self._pusher is not None:
            self._pusher.join(2.0)
        if self.server is not None:
            self.server.stop()
            self.server = None

    def views(self) -> list[ClientView]:
        """Views of the connected clients."""
        with self._lock:
            return list(self._views.values())

    def _connect(self, client: viser.ClientHandle) -> None:
        with self._lock:
            self._connecting.add(client.client_id)
        try:
            self._open_view(client)
        finally:
            with self._lock:
                self._connecting.discard(client.client_id)
                self._left_early.discard(client.client_id)

    def _open_view(self, client: viser.ClientHandle) -> None:
        try:
            session = self.sessions.create("viewer")
        except SessionsFull as exc:
            client.gui.add_markdown(f"**{exc}.**")
            logger.info("client %d refused: %s", client.client_id, exc)
            return
        try:
            view = ClientView(client, session, self.catalogue, self.settings)
        except Exception:
            logger.exception("could not build the view of client %d", client.client_id)
            self.sessions.close(session.id, "view failed")
            return
        with self._lock:
            left = client.client_id in self._left_early
            if not left:
                self._views[client.client_id] = view
        if left:  # its disconnect came while the view was built: nobody will close it
            view.close("disconnected", notify=False)
            self.sessions.close(session.id, "viewer disconnected")
            return
        logger.info("client %d plays session %s", client.client_id, log_tag(session.id))

    def _disconnect(self, client: viser.ClientHandle) -> None:
        with self._lock:
            view = self._views.pop(client.client_id, None)
            if view is None and client.client_id in self._connecting:
                self._left_early.add(client.client_id)
        if view is not None:
            view.close("disconnected", notify=False)
            self.sessions.close(view.session.id, "viewer disconnected")

    def _session_closed(self, session: Session) -> None:
        with self._lock:
            views = [v for v in self._views.values() if v.session is session]
        for view in views:
            view.close(session.closed_reason or "closed")

    def _push(self) -> None:
        period = 1.0 / self.settings.scene_hz
        next_t = time.perf_counter()
        while not self._stop.is_set():
            next_t += period
            for view in self.views():
                t0 = time.perf_counter()
                try:
                    view.render()
                except Exception:
                    logger.exception("rendering client %d failed", view.client.client_id)
                self.render_seconds.append(time.perf_counter() - t0)
            wait = next_t - time.perf_counter()
            if wait > 0:
                self._stop.wait(wait)
            else:
                next_t = time.perf_counter()
