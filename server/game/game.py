"""The interactive game of §VII: the actor reaches, iCub recognizes, blinks and counters.

One :class:`Game` is one table: an online recognizer (``clp.recognition``) fed
with the actor's wrist marker, and the simulated robot (``server.robot``). Its
caller drives it at 100 Hz — :meth:`Game.observe` for every marker sample,
:meth:`Game.step` once per control tick — and forwards the events it returns.

A *cycle* is one reach of the actor:

    waiting    the hand is still; the recognizer waits for the onset speed
    observing  the mental simulation runs; the signals evolve (eq. 11–12)
    decided    rs_top1 / rs_top2 > Υ: iCub blinks and runs the counter action
    → the cycle ends when the actor's hand leaves the objects (the robot then
      returns to rest), or, undecided, when the movement is over.

The cycle's truth is the recording's label when there is one; for a dragged
marker it is the hypothesis whose goal the hand came closest to.
No math of the paper lives here: it is all in ``clp``.

A *fault* of the simulation (:meth:`Robot.fault` after a tick, or an exception
raised by the tick) resets the robot to rest, keeping its clock, and emits a
``fault`` event. The recognizer's cycle is kept — recognition never reads the
simulation — so a decided cycle closes at once, as if the counter action had
ended there; the caller decides what repeated faults mean (``server.game.sessions``).
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from clp.evaluation import (
    decision_fraction,
    decision_summary,
    is_late,
    movement_fraction,
)
from clp.learning import ModelSet
from clp.recognition import Decision, OnlineRecognizer, RecognitionConfig
from server.game.events import (
    Blink,
    CounterActionStarted,
    CycleEnded,
    DecisionMade,
    Fault,
    GameEvent,
    GameState,
    Onset,
    PhaseChange,
    ScoreOut,
)
from server.robot.controller import counter_action
from server.robot.robot import KinematicState, Robot

Array = NDArray[np.float64]

logger = logging.getLogger(__name__)

PHASES: tuple[str, ...] = ("waiting", "observing", "decided")


@dataclass(frozen=True)
class GameConfig:
    """Timing rules of the game around the recognizer and the robot."""

    still_s: float = 0.8
    """After the onset, a hand slower than the onset speed for this long has stopped."""
    speed_window_s: float = 0.05
    """Finite-difference span (s) of the hand speed used for that rule."""
    reach_tolerance: float = 0.02
    """The robot's hand has reached its goal within this distance (m)."""
    reach_timeout_s: float = 3.0
    """Longest a counter action runs once the actor is done, before the robot returns."""
    hold_s: float = 4.0
    """A dragged hand still for this long after a decision sends the robot back."""
    lookahead_s: float = 1.0
    """How far ahead of the observation the mental simulation is drawn."""
    lookahead_steps_per_tick: int = 1
    """Extra simulation steps per tick while catching up with the lookahead."""

    def __post_init__(self) -> None:
        for name in ("still_s", "speed_window_s", "reach_tolerance", "reach_timeout_s", "hold_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if not self.lookahead_s >= 0:
            raise ValueError(f"lookahead_s must be >= 0, got {self.lookahead_s}")
        if self.lookahead_steps_per_tick < 0:
            raise ValueError(
                f"lookahead_steps_per_tick must be >= 0, got {self.lookahead_steps_per_tick}"
            )


@dataclass(frozen=True)
class CycleResult:
    """How one reach of the actor went."""

    index: int
    """Cycle number in the session, from 1."""
    name: str
    """What the actor played (a recording's name, or ``drag``/``stream``)."""
    truth: str | None
    """The label the actor performed, e.g. ``R(LO)``."""
    truth_source: str
    """``label`` (from the recording), ``nearest goal`` (the goal the hand came
    closest to after the onset) or ``none`` (the hand never moved)."""
    decision: str | None
    """The recognized label, or None if undecided."""
    decision_t: float | None
    """Time stamp (s) of the decision, in the observation's clock."""
    fraction: float | None
    """(t_decision − onset) / (end − onset) of the movement (speed rule)."""
    blinked: bool
    counter_action: str | None
    """The learned action the robot ran, e.g. ``B`` (against T), or None."""
    arm: str | None
    """``left`` or ``right``."""
    reach_error: float | None
    """Closest the robot's hand came to its goal (m) while acting."""
    reach_time: float | None
    """Seconds from the decision until the hand was within ``reach_tolerance``."""

    @property
    def late(self) -> bool:
        """Decided only after the reach had ended (the paper's protocol: not a success)."""
        return self.decision is not None and is_late(self.fraction)

    @property
    def correct(self) -> bool:
        """Decided by the end of the reach and equal to the truth."""
        return self.decision is not None and self.decision == self.truth and not self.late

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        return {
            "index": self.index,
            "name": self.name,
            "truth": self.truth,
            "truth_source": self.truth_source,
            "decision": self.decision,
            "decision_t": self.decision_t,
            "fraction": self.fraction,
            "late": self.late,
            "correct": self.correct,
            "blinked": self.blinked,
            "counter_action": self.counter_action,
            "arm": self.arm,
            "reach_error": self.reach_error,
            "reach_time": self.reach_time,
        }


@dataclass
class Score:
    """Recognitions right and wrong over a session."""

    right: int = 0
    wrong: int = 0
    late: int = 0
    """Decided only after the reach had ended."""
    undecided: int = 0
    fractions: list[float] = field(default_factory=list)

    def add(self, cycle: CycleResult) -> None:
        """Count a finished cycle."""
        if cycle.decision is None:
            self.undecided += 1
        elif cycle.late:
            self.late += 1
        elif cycle.correct:
            self.right += 1
        else:
            self.wrong += 1
        if cycle.fraction is not None:
            self.fractions.append(cycle.fraction)

    @property
    def mean_decision_percent(self) -> float | None:
        """Mean decision time as % of the movement, over decided cycles."""
        return float(100 * np.mean(self.fractions)) if self.fractions else None

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        return {
            "right": self.right,
            "wrong": self.wrong,
            "late": self.late,
            "undecided": self.undecided,
            "mean_decision_percent": self.mean_decision_percent,
        }


@dataclass(frozen=True)
class SimulationFault:
    """A simulation fault the game recovered from by resetting the robot."""

    reason: str
    """What was wrong, e.g. ``qvel not finite``."""
    robot_t: float
    """Simulation time (s) of the tick that failed."""
    resets: int
    """Resets of this game's simulation so far, this one included."""
    error: Exception | None = None
    """The exception the tick raised, if that was the fault."""


#: How many of the session's last cycles a snapshot carries (the viewer's history).
HISTORY_SHOWN = 12


@dataclass(frozen=True)
class CycleVisuals:
    """What a viewer draws of one cycle's observation (kept on show after it closes)."""

    rollouts: Array
    """Mental simulations, shape (n_steps, n_hypotheses, 3) (empty before onset)."""
    observed: Array
    """The observed wrist path (seen samples), shape (n, 3)."""
    signals: Array
    """Latest recognition signals, shape (n_hypotheses,)."""
    decision: Decision | None
    decision_point: Array | None
    """The wrist's last seen position when Υ decided, shape (3,), or None."""
    signal_t: Array
    """Seconds since the onset of every sample since the onset, shape (m,)."""
    signal_history: Array
    """The recognition signals at those samples, shape (m, n_hypotheses)."""
    decision_since_onset: float | None
    """Seconds from the onset to Υ's decision, or None."""


@dataclass(frozen=True)
class GameSnapshot:
    """Everything a viewer shows, at one instant (immutable; safe to hand to another thread)."""

    t: float
    """Robot simulation time (s)."""
    phase: str
    robot_phase: str
    labels: tuple[str, ...]
    signals: Array
    """Recognition signals, shape (n_hypotheses,)."""
    wrist: Array | None
    """Latest wrist sample, shape (3,), or None while not seen."""
    observed: Array
    """The cycle's observed wrist path (seen samples), shape (n, 3)."""
    rollouts: Array
    """Mental simulations, shape (n_steps, n_hypotheses, 3) (empty before onset)."""
    decision: Decision | None
    decision_fraction: float | None
    blinking: bool
    eyelid_open: float
    robot: KinematicState
    robot_goal: Array | None
    hands: Mapping[str, Array]
    score: ScoreOut
    cycles: int
    last_cycle: CycleResult | None
    objects: Mapping[str, Array]
    goals: Array
    """Goal of every hypothesis, shape (n_hypotheses, 3)."""
    decision_point: Array | None = None
    """Where the wrist was when Υ decided, shape (3,), or None."""
    signal_t: Array = field(default_factory=lambda: np.zeros(0))
    """Seconds since the onset of each observed sample, shape (m,)."""
    signal_history: Array = field(default_factory=lambda: np.zeros((0, 0)))
    """The recognition signals over the observation, shape (m, n_hypotheses)."""
    decision_since_onset: float | None = None
    """Seconds from the onset to Υ's decision, or None."""
    history: tuple[CycleResult, ...] = ()
    """The session's last cycles (at most ``HISTORY_SHOWN``), oldest first."""


class Game:
    """One game table: the recognizer and the robot, driven by its caller at 100 Hz.

    Args:
        model_set: the learned CLPs (for recognition and for the robot's counter actions).
        objects: object name → scene position, shape (3,).
        robot: the simulated iCub at a table with these objects.
        threshold: Υ.
        config: game timing.
    """

    def __init__(
        self,
        model_set: ModelSet,
        objects: Mapping[str, Array],
        robot: Robot,
        threshold: float = 4.0,
        config: GameConfig | None = None,
    ) -> None:
        self.model_set = model_set
        self.objects = {k: np.asarray(v, dtype=float).copy() for k, v in objects.items()}
        self.robot = robot
        self.config = config or GameConfig()
        self.recognizer = OnlineRecognizer(
            model_set, self.objects, RecognitionConfig(threshold=threshold)
        )
        self.goals = np.stack([h.goal for h in self.recognizer.hypotheses])
        self.score = Score()
        self.cycles: list[CycleResult] = []
        self.wrist: Array | None = None
        self.sim_resets = 0
        """Times the simulation was reset after a fault."""
        self.last_fault: SimulationFault | None = None
        self._shown: CycleVisuals | None = None
        self._new_cycle("idle", None, None, False)

    # ---- configuration -----------------------------------------------------------

    @property
    def threshold(self) -> float:
        """Υ of the recognizer."""
        return self.recognizer.config.threshold

    @property
    def labels(self) -> tuple[str, ...]:
        """Hypothesis labels, e.g. ``("L(LO)", "L(RO)", ...)``."""
        return tuple(self.recognizer.labels)

    def set_threshold(self, threshold: float) -> None:
        """Change Υ; it applies from the next cycle."""
        config = RecognitionConfig(threshold=threshold)
        self.recognizer = OnlineRecognizer(self.model_set, self.objects, config)
        self._new_cycle(self._name, self._truth_label, self._bounds, self._auto_end)

    def set_objects(self, objects: Mapping[str, Array]) -> None:
        """Move the objects the recognizer reasons about (the robot's table stays)."""
        objs = {k: np.asarray(v, dtype=float).copy() for k, v in objects.items()}
        if set(objs) != set(self.objects):
            raise ValueError(f"objects must be {sorted(self.objects)}, got {sorted(objs)}")
        if all(np.array_equal(objs[k], self.objects[k]) for k in objs):
            return
        self.objects = objs
        config = self.recognizer.config
        self.recognizer = OnlineRecognizer(self.model_set, self.objects, config)
        self.goals = np.stack([h.goal for h in self.recognizer.hypotheses])
        self._new_cycle(self._name, self._truth_label, self._bounds, self._auto_end)

    def start_cycle(
        self,
        name: str,
        label: str | None = None,
        bounds: tuple[float, float] | None = None,
        auto_end: bool = False,
    ) -> list[GameEvent]:
        """A new observation starts (a replay or a stream): close the current one.

        Args:
            name: what is played, for the cycle's record.
            label: the true label if known, e.g. ``R(LO)``.
            bounds: the movement's onset and end (s) if known in advance, so that
                the decision's fraction can be shown at once.
            auto_end: end cycles when the hand stops (a dragged marker); otherwise
                only :meth:`actor_done` ends them, as the end of a recording does.
        """
        events: list[GameEvent] = []
        if self.robot.phase == "acting":
            self.robot.actor_left()
        if self.phase != "waiting" or self._times:
            events = self._finish()
        self._new_cycle(name, label, bounds, auto_end)
        return events

    def _new_cycle(
        self, name: str, label: str | None, bounds: tuple[float, float] | None, auto_end: bool
    ) -> None:
        self.recognizer.reset()
        self.phase = "waiting"
        self._name = name
        self._truth_label = label
        self._bounds = bounds
        self._auto_end = auto_end
        self._times: list[float] = []
        self._samples: list[Array | None] = []
        self._seen: list[Array] = []
        self._seen_t: list[float] = []
        self._still_since: float | None = None
        self._actor_done = False
        self._movement_over = False
        self._decision: Decision | None = None
        self._decision_fraction: float | None = None
        self._decided_at_robot_t: float | None = None
        self._decision_point: Array | None = None
        self._signal_t: list[float] = []
        self._signal_rows: list[Array] = []
        self._blinked = False
        self._counter: str | None = None
        self._arm: str | None = None
        self._reach_error: float | None = None
        self._reach_time: float | None = None
        self._sim_until = -np.inf
        self._closest = np.full(len(self.recognizer.hypotheses), np.inf)
        self._signals = np.full(
            len(self.recognizer.hypotheses), 1 / len(self.recognizer.hypotheses)
        )

    # ---- the 100-Hz interface ----------------------------------------------------

    def observe(self, t: float, wrist: Array | None) -> list[GameEvent]:
        """One marker sample: time stamp (s) and wrist position (3,) or None if not seen."""
        events: list[GameEvent] = []
        x = None if wrist is None else np.asarray(wrist, dtype=float)
        if x is not None and np.isnan(x).any():
            x = None
        if self._times and t <= self._times[-1]:
            raise ValueError(f"time stamps must increase: {t} after {self._times[-1]}")
        self.wrist = x
        self.robot.update_actor(x)
        self._times.append(float(t))
        self._samples.append(x)
        if x is not None:
            self._seen.append(x)
            self._seen_t.append(float(t))
        was_started = self.recognizer.onset_time is not None
        out = self.recognizer.feed(t, x)
        self._signals = out.signals
        if out.started and not was_started:
            self.phase = "observing"
            events.append(Onset(t=float(t)))
            events.append(self._phase_event())
        if out.started:
            self._signal_t.append(float(t))
            self._signal_rows.append(out.signals)
            self._extend_simulation(float(t))
            self._track_stillness()
            if x is not None:
                self._closest = np.minimum(self._closest, np.linalg.norm(self.goals - x, axis=1))
        if out.decision is not None and self._decision is None:
            events += self._on_decision(out.decision)
        return events

    def step(self) -> list[GameEvent]:
        """One control tick of the robot, then the cycle's bookkeeping.

        On a simulation fault the robot is reset first and the events start with a
        :class:`~server.game.events.Fault` (see the module docstring).
        """
        events: list[GameEvent] = []
        robot_phase = self.robot.phase
        t = self.robot.time
        error: Exception | None = None
        try:
            self.robot.step()
            reason = self.robot.fault()
        except Exception as exc:  # the simulation's; recovered from, handed to the caller
            error, reason = exc, f"the tick raised {type(exc).__name__}: {exc}"
        if reason is not None:
            events.append(self._recover(reason, t, error))
        if self.phase == "decided":
            self._track_reach()
            held = (
                self._movement_over
                and self._still_since is not None
                and self._seen_t[-1] - self._still_since >= self.config.hold_s
            )
            if self.robot.phase == "acting" and (
                (self._actor_done and self._reach_finished()) or held
            ):
                self.robot.actor_left()
            if self.robot.phase != "acting":
                events += self._finish()
        elif self.phase == "observing" and (self._actor_done or self._movement_over):
            events += self._finish()
        if self.robot.phase != robot_phase and not (events and isinstance(events[-1], PhaseChange)):
            events.append(self._phase_event())
        return events

    def actor_done(self) -> list[GameEvent]:
        """The actor finished (a replay or a stream ended): close the cycle when possible."""
        self._actor_done = True
        if self.phase == "waiting" and self._times:
            return self._finish()
        return []

    def actor_left(self) -> None:
        """The actor's hand went away (e.g. the player pressed reset): the robot returns."""
        self._actor_done = True
        self.robot.actor_left()

    @property
    def decision(self) -> Decision | None:
        """The current cycle's decision, if taken."""
        return self._decision

    @property
    def decision_fraction(self) -> float | None:
        """Its fraction of the movement, when the movement is known in advance (a replay)."""
        return self._decision_fraction

    @property
    def idle(self) -> bool:
        """No cycle open and the robot at rest."""
        return self.phase == "waiting" and not self._times and self.robot.phase == "rest"

    # ---- internals ---------------------------------------------------------------

    def _recover(self, reason: str, t: float, error: Exception | None) -> Fault:
        self.sim_resets += 1
        self.last_fault = SimulationFault(reason, t, self.sim_resets, error)
        self.robot.reset(time=t + self.robot.config.dt)
        return Fault(reason=reason, robot_t=t, resets=self.sim_resets)

    def _extend_simulation(self, t: float) -> None:
        cfg = self.config
        dt = self.model_set.primitive.dt
        target = min(
            t + cfg.lookahead_s, max(self._sim_until, t) + cfg.lookahead_steps_per_tick * dt
        )
        if target > self._sim_until:
            self.recognizer.simulate_to(target)
            self._sim_until = target

    def _track_stillness(self) -> None:
        cfg = self.config
        if len(self._seen_t) < 2 or not self._auto_end:
            return
        t_now = self._seen_t[-1]
        k = len(self._seen_t) - 1
        while k > 0 and t_now - self._seen_t[k - 1] <= cfg.speed_window_s + 1e-9:
            k -= 1
        if k == len(self._seen_t) - 1:
            return
        span = t_now - self._seen_t[k]
        speed = float(np.linalg.norm(self._seen[-1] - self._seen[k])) / span
        if speed > self.model_set.onset_speed:
            self._still_since = None
        elif self._still_since is None:
            self._still_since = t_now
        elif t_now - self._still_since >= cfg.still_s:
            self._movement_over = True
        if self._still_since is None:
            self._movement_over = False

    def _on_decision(self, d: Decision) -> list[GameEvent]:
        self._decision = d
        self._decision_point = self._seen[-1].copy() if self._seen else None
        self.phase = "decided"
        if self._bounds is not None:
            onset, end = self._bounds
            self._decision_fraction = decision_fraction(d.t, onset, end)
        events: list[GameEvent] = [
            DecisionMade(
                **decision_summary(d, self._decision_fraction), signals=d.signals.tolist()
            ),
            self._phase_event(),
        ]
        if d.object in ("LO", "RO") and self.robot.decide(d.action, d.object):
            self._blinked = True
            self._decided_at_robot_t = self.robot.time
            self._counter = counter_action(d.action)
            self._arm = self.robot.acting_side
            goal = self.robot.goal
            events.append(Blink(t=d.t, robot_t=self.robot.time))
            events.append(
                CounterActionStarted(
                    action=self._counter,
                    against=d.label,
                    arm=self._arm,
                    goal=None if goal is None else goal.tolist(),
                )
            )
        else:
            logger.info("decision %s not acted on (robot %s)", d.label, self.robot.phase)
        return events

    def _track_reach(self) -> None:
        goal, side = self.robot.goal, self.robot.acting_side
        if goal is None or side is None:
            return
        err = float(np.linalg.norm(self.robot.hand_position(side) - goal))
        if self._reach_error is None or err < self._reach_error:
            self._reach_error = err
        if (
            self._reach_time is None
            and err < self.config.reach_tolerance
            and self._decided_at_robot_t is not None
        ):
            self._reach_time = self.robot.time - self._decided_at_robot_t

    def _reach_finished(self) -> bool:
        if self._reach_time is not None:
            return True
        if self._decided_at_robot_t is None:
            return True
        return self.robot.time - self._decided_at_robot_t >= self.config.reach_timeout_s

    def _truth(self) -> tuple[str | None, str]:
        if self._truth_label is not None:
            return self._truth_label, "label"
        if not np.isfinite(self._closest).any():
            return None, "none"
        return self.labels[int(np.argmin(self._closest))], "nearest goal"

    def _movement_fraction(self) -> float | None:
        d = self._decision
        if d is None:
            return None
        if self._decision_fraction is not None:
            return self._decision_fraction
        t = np.asarray(self._times)
        x = np.stack([np.full(3, np.nan) if s is None else s for s in self._samples])
        return movement_fraction(t, x, self.model_set, d.t)

    def _finish(self) -> list[GameEvent]:
        truth, source = self._truth()
        d = self._decision
        cycle = CycleResult(
            index=len(self.cycles) + 1,
            name=self._name,
            truth=truth,
            truth_source=source,
            decision=None if d is None else d.label,
            decision_t=None if d is None else d.t,
            fraction=self._movement_fraction(),
            blinked=self._blinked,
            counter_action=self._counter,
            arm=self._arm,
            reach_error=self._reach_error,
            reach_time=self._reach_time,
        )
        self.cycles.append(cycle)
        self.score.add(cycle)
        self._shown = self._visuals()
        logger.info(
            "cycle %d (%s): truth %s, decision %s", cycle.index, cycle.name, truth, cycle.decision
        )
        self._new_cycle(self._name, None, None, self._auto_end)
        return [
            CycleEnded(**cycle.to_dict(), score=ScoreOut(**self.score.to_dict())),
            self._phase_event(),
        ]

    def _phase_event(self) -> PhaseChange:
        return PhaseChange(phase=self.phase, robot_phase=self.robot.phase, robot_t=self.robot.time)

    def state_event(self) -> GameState:
        """The periodic state message of the WebSocket."""
        hands = self.robot.hand_positions
        return GameState(
            t=self._times[-1] if self._times else None,
            robot_t=self.robot.time,
            phase=self.phase,
            robot_phase=self.robot.phase,
            signals=self._signals.tolist(),
            eyelid_open=self.robot.eyelid_open,
            hands={k: v.tolist() for k, v in hands.items()},
            wrist=None if self.wrist is None else self.wrist.tolist(),
        )

    def _visuals(self) -> CycleVisuals:
        seen = np.asarray(self._seen) if self._seen else np.zeros((0, 3))
        onset = self.recognizer.onset_time
        n = len(self.recognizer.hypotheses)
        if self._signal_rows and onset is not None:
            signal_t = np.asarray(self._signal_t) - onset
            history = np.asarray(self._signal_rows)
        else:
            signal_t, history = np.zeros(0), np.zeros((0, n))
        return CycleVisuals(
            rollouts=self.recognizer.rollouts,
            observed=seen,
            signals=self._signals.copy(),
            decision=self._decision,
            decision_point=self._decision_point,
            signal_t=signal_t,
            signal_history=history,
            decision_since_onset=(
                None if self._decision is None or onset is None else self._decision.t - onset
            ),
        )

    def snapshot(self) -> GameSnapshot:
        """The state for a viewer; until the next onset it still shows the last cycle."""
        robot = self.robot
        fraction = self._decision_fraction
        if self.recognizer.onset_time is None and self._shown is not None:
            shown = self._shown
            fraction = self.cycles[-1].fraction if self.cycles else None
        else:
            shown = self._visuals()
        return GameSnapshot(
            t=robot.time,
            phase=self.phase,
            robot_phase=robot.phase,
            labels=self.labels,
            signals=shown.signals,
            wrist=None if self.wrist is None else self.wrist.copy(),
            observed=shown.observed,
            rollouts=shown.rollouts,
            decision=shown.decision,
            decision_fraction=fraction,
            blinking=robot.blinking,
            eyelid_open=robot.eyelid_open,
            robot=robot.kinematic_state(),
            robot_goal=robot.goal,
            hands=robot.hand_positions,
            score=ScoreOut(**self.score.to_dict()),
            cycles=len(self.cycles),
            last_cycle=self.cycles[-1] if self.cycles else None,
            objects={k: v.copy() for k, v in self.objects.items()},
            goals=self.goals.copy(),
            decision_point=shown.decision_point,
            signal_t=shown.signal_t,
            signal_history=shown.signal_history,
            decision_since_onset=shown.decision_since_onset,
            history=tuple(self.cycles[-HISTORY_SHOWN:]),
        )
