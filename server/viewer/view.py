"""One browser's view: its scene nodes, its GUI panel and the callbacks of its controls.

A :class:`ClientView` is bound to the browser's own game session. Its
controls (viser's threads) post to the session; :meth:`ClientView.render`
(the pusher thread, ``server.viewer.scene``) draws the session's latest
snapshot: the nodes (``server.viewer.nodes``) inside ``client.atomic()``,
then the panel's HTML (``server.viewer.panel``) where it changed.
"""

from __future__ import annotations

import dataclasses
import logging
import threading
import time
from collections import deque
from typing import Any

import numpy as np
import viser

from clp.evaluation import Condition
from clp.recordings import Recording
from server.game.catalogue import UPLOADS, Catalogue
from server.game.events import Blink, CycleEnded, DecisionMade, Error, GameEvent, Restarted
from server.game.game import GameSnapshot
from server.game.sessions import DragControl, GameSession
from server.game.uploads import UPLOAD_SPLIT, UploadStore
from server.settings import Settings
from server.viewer.camera import (
    FACE,
    FACE_CUT_S,
    OVERVIEW,
    PRESETS,
    CameraPose,
    drag_target,
    fit_to_aspect,
)
from server.viewer.keyboard import NUDGE_KEYS, NUDGE_STEP, NUDGES, MarkerGlide, nudge_button
from server.viewer.nodes import MARKER_START, SceneNodes
from server.viewer.panel import (
    ViewFacts,
    cycle_message,
    ended_markdown,
    hex_colour,
    history_html,
    hypothesis_colour,
    option_key,
    recording_option,
    score_html,
    signal_plot_data,
    signals_html,
    status_html,
    summary_html,
)

#: Least time between two redraws of the signal plot (s): its data is resent whole.
PLOT_PERIOD_S = 0.1
#: The bounds of the panel's number inputs (they are also enforced here: a typed
#: number reaches the server before the input clamps it).
SPEED_RANGE = (0.5, 2.0)
OCCLUDED_RANGE = (0, 80)
THRESHOLD_RANGE = (1.5, 10.0)


def clamped(value: float, bounds: tuple[float, float]) -> float:
    """``value`` within ``bounds``."""
    return float(min(max(value, bounds[0]), bounds[1]))


logger = logging.getLogger(__name__)


class ClientView:
    """The scene and GUI of one viser client, bound to its game session."""

    def __init__(
        self,
        client: viser.ClientHandle,
        session: GameSession,
        catalogue: Catalogue,
        settings: Settings,
    ) -> None:
        self.client = client
        self.session = session
        self.catalogue = catalogue
        self.settings = settings
        self._events: deque[GameEvent] = deque(maxlen=1000)
        self._drag: DragControl | None = None
        self._blinks = 0
        self._last_html: dict[str, str] = {}
        self._decision_shown_at: float | None = None
        # When to go back after the cut to iCub's face (the robot's clock, so the cut
        # lasts as long in the game however the page lags), to which pose, and whether
        # to fit it to the canvas (a preset) or not (where the player had put it).
        self._cut_back: tuple[float, CameraPose, bool] | None = None
        self._cut_pending = False
        self._message = "Choose an actor and press Play (or drag the marker)."
        self._closed = False
        self._plot_key: tuple[Any, ...] = ()
        self._plot_at = 0.0
        table = session.table
        self.labels = table.labels
        self.nodes = SceneNodes(client, table.model, table.labels, dict(table.objects), table.goals)
        # The preset last applied (as framed, before fitting it to the canvas; None when
        # the camera was put back where the player had it), and the canvas aspect it was
        # fitted to with the camera position that gave (None before the first report).
        self._preset: CameraPose | None = OVERVIEW
        self._fitted: tuple[float, np.ndarray] | None = None
        self.apply_camera(OVERVIEW)
        client.camera.on_update(self._on_camera_update)
        self._grab_offset = np.zeros(3)
        self._grab_camera = np.array(OVERVIEW.position)
        self.nodes.handle.on_drag("left")(self._on_drag)
        self.nodes.handle.on_drag("left", modifier="shift")(self._on_drag)
        self._glide = MarkerGlide(np.asarray(MARKER_START), self._on_glide)
        self._build_gui()
        self._unsubscribe = session.subscribe(self._events.append)

    # ---- construction ------------------------------------------------------------

    def _build_gui(self) -> None:
        gui = self.client.gui
        game = self.session.table
        gui.add_markdown(
            "**Closed Loop Primitives — the iCub game.** Reach one of the two objects "
            "from its left, right, top or bottom; iCub blinks when it has recognized "
            "what you do and answers on the opposite side of that object."
        )
        self.status_html = gui.add_html(status_html(self._facts(), None))
        self.signals_html = gui.add_html(signals_html(game.labels, None))
        series = (
            viser.uplot.Series(label="s since onset"),
            *(
                viser.uplot.Series(
                    label=label, stroke=hex_colour(hypothesis_colour(label)), width=2
                )
                for label in game.labels
            ),
            viser.uplot.Series(label="Υ decided", stroke="#111111", width=2, dash=(6, 4)),
        )
        self.signal_plot = gui.add_uplot(
            signal_plot_data(None, len(game.labels)),
            series,
            title="Recognition signals over the reach",
            scales={"x": {"time": False}, "y": {"range": (0.0, 1.0)}},
            legend={"show": False},
            height=170,
        )
        self.summary_html = gui.add_html(summary_html(None))
        self.score_html = gui.add_html(score_html(None))
        self.history_html = gui.add_html(history_html(()))
        with gui.add_folder("Actor"):
            self.mode = gui.add_dropdown(
                "Actor", ("Mocap replay", "Drag the marker"), initial_value="Mocap replay"
            )
            self.mode.on_update(lambda _: self._on_mode())
            options = self._recording_options()
            self.recording = gui.add_dropdown("Recording", options, initial_value=options[0])
            self.recording.on_update(lambda _: self._show_remove())
            # Number inputs, not sliders: viser's sliders have no accessible name, its
            # number inputs are labelled and step with the arrow keys.
            self.speed = gui.add_number(
                "Speed ×", 1.0, min=SPEED_RANGE[0], max=SPEED_RANGE[1], step=0.1
            )
            self.occlusion = gui.add_dropdown(
                "Occlusion", ("none", "begin", "middle", "end"), initial_value="none"
            )
            self.occluded = gui.add_number(
                "Occluded %",
                20,
                min=OCCLUDED_RANGE[0],
                max=OCCLUDED_RANGE[1],
                step=5,
                disabled=True,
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
            buttons = {nudge_button(d): d for d in NUDGES}
            self.nudge = gui.add_button_group(
                "Move the marker",
                tuple(buttons),
                visible=False,
                hint=f"Each press moves it {100 * NUDGE_STEP:.0f} cm; the keys in "
                "brackets work anywhere but in a text field.",
            )
            self.nudge.on_click(lambda _: self._on_nudge(buttons[str(self.nudge.value)]))
            self.nudge_keys = [self._nudge_command(d) for d in NUDGES]
            self.marker_visible = gui.add_checkbox("Marker seen", initial_value=True, visible=False)
            self.marker_visible.on_update(lambda _: self._on_marker_visible())
            self.back = gui.add_button("Marker back to start", visible=False)
            self.back.on_click(lambda _: self._on_back())
            self.stop = gui.add_button("Stop (the actor leaves)", icon=viser.Icon.PLAYER_STOP)
            self.stop.on_click(lambda _: self._on_stop())
        with gui.add_folder("Camera"):
            self.camera_view = gui.add_dropdown(
                "View", tuple(PRESETS), initial_value=next(iter(PRESETS))
            )
            self.camera_view.on_update(lambda _: self._on_camera_view())
            self.face_cut = gui.add_checkbox("Cut to iCub's face at the decision", True)
        # Open: a folder's header is not reachable with the keyboard in viser 1.1.
        with gui.add_folder("Recognizer"):
            self.threshold = gui.add_number(
                "Υ (threshold)",
                float(self.settings.threshold),
                min=THRESHOLD_RANGE[0],
                max=THRESHOLD_RANGE[1],
                step=0.5,
            )
            self.threshold.on_update(
                lambda _: self.session.set_threshold(clamped(self.threshold.value, THRESHOLD_RANGE))
            )
            reset = gui.add_button("Reset the score")
            reset.on_click(lambda _: self.session.reset_score())
            gui.add_markdown(
                "Each curve is one hypothesis' mental simulation from the first observed "
                "state; it thins and fades as its recognition signal drops. A decision "
                "is taken when the best signal exceeds Υ times the second best."
            )

    def _nudge_command(self, direction: str) -> viser.CommandHandle:
        """The key of a *Move the marker* button (also listed in viser's command palette,
        Ctrl+K); enabled while the marker is dragged."""
        command = self.client.gui.add_command(
            f"Marker: {direction.lower()}",
            description=f"move the dragged marker {100 * NUDGE_STEP:.0f} cm",
            hotkey=NUDGE_KEYS[direction],  # type: ignore[arg-type]
            disabled=True,
        )
        command.on_trigger(lambda _: self._on_nudge(direction))
        return command

    def _recording_options(self) -> tuple[str, ...]:
        listed = self.catalogue.ordered()
        uploaded = [e for e in listed if e.split == UPLOAD_SPLIT]
        entries = [e for e in listed if e.split == "test"] or [
            e for e in listed if e.split != UPLOAD_SPLIT
        ]
        options = [recording_option(e) for e in entries + uploaded]
        return tuple(options) or ("(no recordings found)",)

    # ---- callbacks (viser's threads) ---------------------------------------------

    def _recording_for(self, option: str) -> Recording:
        return self.catalogue.get(option_key(option)).read()

    def _on_play(self) -> None:
        try:
            self.mode.value = "Mocap replay"  # type: ignore[misc]
            recording = self._recording_for(self.recording.value)
            occluded = clamped(self.occluded.value, OCCLUDED_RANGE)
            fraction = occluded / 100 if self.occlusion.value != "none" else 0.0
            speed = clamped(self.speed.value, SPEED_RANGE)
            condition = Condition(self.occlusion.value, fraction, speed)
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
        self.recording.value = recording_option(entry)  # type: ignore[misc]
        self._message = f"Uploaded {f.name} as {entry.key}; press Play."
        self._show_remove()

    def _selected_upload(self) -> str | None:
        """The name of the selected recording if it is an upload, else None."""
        key = option_key(str(self.recording.value))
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
        self.nudge.visible = dragging
        for command in self.nudge_keys:
            command.disabled = not dragging
        self.nodes.handle.visible = dragging
        if dragging:
            start = np.asarray(self.nodes.handle.position)
            self._glide.reset(start)
            self._drag = self.session.drag(start)
            self._message = (
                "Drag the orange marker to an object's side: it follows the pointer on the "
                "plane facing you (hold Shift: on the table's plane); or move it with "
                "Move the marker."
            )
        else:
            self._drag = None
            self.session.stop_actor()

    async def _on_drag(self, event: viser.SceneNodeDragEvent[Any]) -> None:
        # async: viser awaits these on its loop, so start, updates and end stay in order
        handle = self.nodes.handle
        if event.phase == "start":
            # the drag's plane is that of the camera when it began
            self._grab_offset = np.asarray(handle.position) - np.asarray(event.start_position)
            self._grab_camera = np.asarray(self.client.camera.position).copy()
            return
        keep = float(handle.position[2]) if event.modifier == "shift" else None
        target = drag_target(self._grab_camera, event.end_position, self._grab_offset, keep)
        if target is None or self._drag is None:
            return
        handle.position = target
        self._glide.reset(target)
        self._drag.move(target)
        self.session.touch()

    def _on_nudge(self, direction: str) -> None:
        if self._drag is None:
            return
        self._glide.nudge(direction)
        self.session.touch()

    def _on_glide(self, position: np.ndarray) -> None:
        # the glide's thread, 100 times a second while the marker moves
        drag = self._drag
        if drag is None or self._closed:
            return
        self.nodes.handle.position = position
        drag.move(position)

    def _on_marker_visible(self) -> None:
        if self._drag is not None:
            self._drag.set_visible(self.marker_visible.value)

    def _on_back(self) -> None:
        self._glide.reset(np.asarray(MARKER_START))
        self.nodes.handle.position = MARKER_START
        drag = self._drag
        if drag is None:
            return
        # Unseen while it jumps back, so the jump is no reach (the recognizer never sees it).
        drag.set_visible(False)
        drag.move(np.asarray(MARKER_START))
        if self.marker_visible.value:
            timer = threading.Timer(0.5, lambda: drag.set_visible(self.marker_visible.value))
            timer.daemon = True
            timer.start()

    def _on_stop(self) -> None:
        self.session.stop_actor()
        self._message = "Stopped."

    def _on_camera_view(self) -> None:
        self._cut_back = None  # the player's choice wins over a cut's way back
        self.apply_camera(PRESETS[str(self.camera_view.value)])

    def _aspect(self) -> float | None:
        try:
            return float(self.client.camera.aspect)
        except (AssertionError, ZeroDivisionError):  # not reported yet
            return None

    def apply_camera(self, pose: CameraPose, fit: bool = True) -> None:
        """Move this client's camera to ``pose``: a preset, fitted to the client's canvas
        (:func:`~server.viewer.camera.fit_to_aspect`), or with ``fit=False`` as it is."""
        aspect = self._aspect() if fit else None
        shown = pose if aspect is None else fit_to_aspect(pose, aspect)
        camera = self.client.camera
        with self.client.atomic():
            camera.fov = float(np.radians(shown.fov_deg))
            camera.position = shown.position
            camera.look_at = shown.look_at
        self._preset = pose if fit else None
        self._fitted = None if aspect is None else (aspect, np.array(shown.position))

    def _camera_is_the_presets(self) -> bool:
        """Whether the camera is still where :meth:`apply_camera` put a preset."""
        if self._preset is None:
            return False
        if self._fitted is None:
            return True
        try:
            position = np.asarray(self.client.camera.position)
        except AssertionError:
            return True
        return bool(np.linalg.norm(position - self._fitted[1]) < 1e-3)

    def _on_camera_update(self, camera: viser.CameraHandle) -> None:
        """Fit the preset again when the canvas' shape changed (its first report, a phone
        turned), unless the player has moved the camera since."""
        aspect = self._aspect()
        if aspect is None or self._closed or self._preset is None:
            return
        fitted = self._fitted
        if fitted is not None and abs(aspect / fitted[0] - 1) < 0.1:
            return
        if fitted is not None and not self._camera_is_the_presets():
            return
        self.apply_camera(self._preset)

    def _current_camera(self) -> CameraPose:
        camera = self.client.camera
        try:
            return CameraPose(
                tuple(float(v) for v in camera.position),  # type: ignore[arg-type]
                tuple(float(v) for v in camera.look_at),  # type: ignore[arg-type]
                float(np.degrees(camera.fov)),
            )
        except (AssertionError, ValueError):  # the client has not reported its camera yet
            return PRESETS[str(self.camera_view.value)]

    def _cut_to_face(self, robot_t: float) -> None:
        if not self.face_cut.value or self._cut_back is not None or self._drag is not None:
            return  # the camera never moves under the pointer of a player who drags
        if self._preset is not None and self._camera_is_the_presets():
            back, fit = self._preset, True
        else:
            back, fit = self._current_camera(), False
        self.apply_camera(FACE)
        self._cut_back = (robot_t + FACE_CUT_S, back, fit)

    def _facts(self) -> ViewFacts:
        return ViewFacts(self.session.id, self.session.actor_kind, self._blinks, self._message)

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
        if self._cut_pending:
            self._cut_pending = False
            self._cut_to_face(snap.t)
        if self._cut_back is not None and snap.t >= self._cut_back[0]:
            _, back, fit = self._cut_back
            self._cut_back = None
            self.apply_camera(back, fit)
        with self.client.atomic():
            self.nodes.update(snap)
        shown = dataclasses.replace(snap, blinking=self.nodes.blink_shown(snap))
        self._set_html(self.status_html, "status", status_html(self._facts(), shown))
        self._set_html(self.signals_html, "signals", signals_html(snap.labels, snap))
        self._set_html(self.score_html, "score", score_html(snap))
        self._set_html(self.summary_html, "summary", summary_html(snap.last_cycle))
        self._set_html(self.history_html, "history", history_html(snap.history))
        self._update_plot(snap)

    def _update_plot(self, snap: GameSnapshot) -> None:
        key = (len(snap.signal_t), snap.decision_since_onset, snap.cycles)
        now = time.monotonic()
        if key == self._plot_key or now - self._plot_at < PLOT_PERIOD_S:
            return
        self._plot_key, self._plot_at = key, now
        self.signal_plot.data = signal_plot_data(snap, len(snap.labels))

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
            self._cut_pending = True
        elif isinstance(event, CycleEnded):
            self._message = cycle_message(event)
        elif isinstance(event, Error):
            self._message = f"Error: {event.message}"
        elif isinstance(event, Restarted):  # a fresh game: nobody plays in it yet
            self._drag = None
            self._blinks = 0
            self.nodes.handle.position = MARKER_START

    def _set_html(self, handle: Any, key: str, content: str) -> None:
        if self._last_html.get(key) != content:
            handle.content = content
            self._last_html[key] = content

    def close(self, reason: str, notify: bool = True) -> None:
        """The session ended: stop rendering and (if the page is still there) say so."""
        if self._closed:
            return
        self._closed = True
        self._glide.stop()
        self._unsubscribe()
        if not notify:
            return
        try:
            self.client.gui.add_markdown(ended_markdown(reason))
        except Exception:
            logger.debug("client %s already gone", self.client.client_id)
