"""The game's events: what a session tells its subscribers (a browser's view, a WebSocket).

One pydantic model per event, told apart by its ``type``; :data:`GameEvent` is
their union. On the WebSocket each is the JSON object of :meth:`GameEventBase.to_wire`
(the fields in declaration order, ``type`` first), and the headless client reads
them back with :func:`parse_event`.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, TypeAdapter

#: A position in the scene frame (m): [x, y, z].
Position = list[float]


class GameEventBase(BaseModel):
    """Frozen; a field also reads as ``event["name"]``, as in the JSON."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    def __getitem__(self, name: str) -> Any:
        if name not in type(self).model_fields:
            raise KeyError(name)
        return getattr(self, name)

    def to_wire(self) -> dict[str, Any]:
        """The JSON object sent on the WebSocket."""
        return self.model_dump()


class Onset(GameEventBase):
    """The actor's hand started moving: the mental simulation runs."""

    type: Literal["onset"] = "onset"
    t: float
    """Time stamp of the onset, in the observation's clock (s)."""


class PhaseChange(GameEventBase):
    """The cycle's or the robot's phase changed."""

    type: Literal["phase"] = "phase"
    phase: str
    """``waiting``, ``observing`` or ``decided``."""
    robot_phase: str
    robot_t: float
    """Robot simulation time (s)."""


class DecisionMade(GameEventBase):
    """rs_top1 / rs_top2 passed Υ (``clp.evaluation.decision_summary`` and the signals)."""

    type: Literal["decision"] = "decision"
    action: str
    object: str
    label: str
    t: float
    fraction: float | None
    """Fraction of the movement; None while the movement's end is unknown (a stream)."""
    late: bool | None
    signals: list[float]
    """Recognition signals at the decision, one per hypothesis."""


class Blink(GameEventBase):
    """iCub blinks: it has recognized the action and acts on it."""

    type: Literal["blink"] = "blink"
    t: float
    robot_t: float


class CounterActionStarted(GameEventBase):
    """The robot runs the counter action."""

    type: Literal["counter_action"] = "counter_action"
    action: str
    """The learned action run, e.g. ``B``."""
    against: str
    """The recognized label, e.g. ``T(RO)``."""
    arm: str | None
    goal: Position | None


class ScoreOut(BaseModel):
    """Recognitions right and wrong in a session."""

    model_config = ConfigDict(frozen=True)

    right: int = Field(description="Decided right, by the end of the reach.")
    wrong: int
    late: int = Field(description="Decided only after the reach had ended (not right).")
    undecided: int
    mean_decision_percent: float | None = Field(
        description="Mean decision time as % of the movement, over decided cycles."
    )


class CycleEnded(GameEventBase):
    """One reach of the actor is over (``server.game.game.CycleResult``), with the score."""

    type: Literal["cycle"] = "cycle"
    index: int
    name: str
    truth: str | None
    truth_source: str
    decision: str | None
    decision_t: float | None
    fraction: float | None
    late: bool
    correct: bool
    blinked: bool
    counter_action: str | None
    arm: str | None
    reach_error: float | None
    reach_time: float | None
    score: ScoreOut


class GameState(GameEventBase):
    """The periodic state of a streamed session (every ``events_every`` samples)."""

    type: Literal["state"] = "state"
    t: float | None
    """Latest sample's time stamp; None before the first."""
    robot_t: float
    phase: str
    robot_phase: str
    signals: list[float]
    eyelid_open: float
    hands: dict[str, Position]
    wrist: Position | None


class Fault(GameEventBase):
    """The simulation failed and was reset to rest (its clock goes on)."""

    type: Literal["fault"] = "fault"
    reason: str
    robot_t: float
    resets: int
    """Resets of this session's simulation so far, this one included."""


class ActorStarted(GameEventBase):
    """A browser's game got a new actor."""

    type: Literal["actor"] = "actor"
    actor: Literal["replay", "drag"]
    name: str


class Ready(GameEventBase):
    """After an ``end``: the cycle is closed and the robot at rest."""

    type: Literal["ready"] = "ready"
    robot_t: float


class Error(GameEventBase):
    """A message or a command was refused, or the loop failed; nothing changed."""

    type: Literal["error"] = "error"
    message: str


class Restarted(GameEventBase):
    """The game's process stopped and a fresh game took its place (same session id).

    The round in progress and the score are lost; an :class:`Error` before it
    says what happened.
    """

    type: Literal["restarted"] = "restarted"
    reason: str
    """How the old process ended, e.g. ``it was killed by signal 9 (SIGKILL)``."""


class Closed(GameEventBase):
    """The session is closed; the last event."""

    type: Literal["closed"] = "closed"
    reason: str


GameEvent = Annotated[
    Onset
    | PhaseChange
    | DecisionMade
    | Blink
    | CounterActionStarted
    | CycleEnded
    | GameState
    | Fault
    | ActorStarted
    | Ready
    | Error
    | Restarted
    | Closed,
    Field(discriminator="type"),
]
"""Any event, told apart by ``type``."""

_EVENT: TypeAdapter[GameEvent] = TypeAdapter(GameEvent)


def parse_event(text: str | bytes) -> GameEvent:
    """An event from its JSON (as the WebSocket carries it); ValidationError if it is none."""
    return _EVENT.validate_json(text)
