"""Pydantic schemas of the REST API; numpy arrays exist only on the far side of them.

Requests are validated here (shapes, lengths, finite numbers, increasing time
stamps) so that a bad body gets a 422 naming the field, and the routers hand
plain numpy arrays to ``clp``.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Annotated, Any, Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    Strict,
    StrictBool,
    ValidationInfo,
    field_validator,
)

from server.game.events import ScoreOut

Array = NDArray[np.float64]

MAX_COORDINATE = 100.0
"""Largest |x|, |y|, |z| accepted (m): the scene is a table top; beyond is a unit mistake."""
MAX_TIME = 1e10
"""Largest |t| accepted (s): Unix time stamps fit; beyond, 10 ms steps are lost to rounding."""


def _integral(value: Any) -> Any:
    # JSON Schema's integer includes 5.0; pydantic's strict int does not.
    if isinstance(value, float) and value.is_integer():
        return int(value)
    return value


# Request fields are strict (true is not 1, "1" is not a number), as their schema says.
Number = Annotated[float, Strict(), Field(allow_inf_nan=False)]
"""A finite JSON number."""
Integer = Annotated[int, Strict(), BeforeValidator(_integral)]
"""A JSON integer (5 or 5.0; not "5", not true)."""
Coordinate = Annotated[Number, Field(ge=-MAX_COORDINATE, le=MAX_COORDINATE)]
Time = Annotated[Number, Field(ge=-MAX_TIME, le=MAX_TIME)]
Vec3 = Annotated[list[Coordinate], Field(min_length=3, max_length=3)]
"""A position [x, y, z] in the scene frame (m): z up, x from the robot toward the actor."""


@dataclass(frozen=True)
class Limits:
    """What the server accepts beyond a body's shape (``Settings`` and the model set).

    Passed as the validation context (``model_validate_json(body, context={"limits": ...})``);
    without it only the shape is checked.
    """

    max_samples: int
    """Most samples in one trajectory."""
    max_duration_s: float
    """Longest time span of one trajectory (s)."""
    objects: tuple[str, ...]
    """Object names the models know."""
    actions: tuple[str, ...]
    """Actions the models know."""


def _limits(info: ValidationInfo) -> Limits | None:
    context = info.context
    return context.get("limits") if isinstance(context, dict) else None


def check_times(t: list[float], limits: Limits | None) -> None:
    """t strictly increasing and within the limits; ValueError naming the problem."""
    if limits is not None and len(t) > limits.max_samples:
        raise ValueError(f"t has {len(t)} samples; at most {limits.max_samples}")
    for i in range(1, len(t)):
        if not t[i] > t[i - 1]:
            raise ValueError(
                f"t must be strictly increasing: t[{i}] = {t[i]} after t[{i - 1}] = {t[i - 1]}"
            )
    if limits is not None and t and t[-1] - t[0] > limits.max_duration_s:
        raise ValueError(
            f"the trajectory spans {t[-1] - t[0]:g} s; at most {limits.max_duration_s:g} s"
        )


def check_wrist(t: list[float] | None, wrist: list[Any]) -> None:
    """One sample per time stamp, the marker seen at least once; ValueError."""
    if t is not None and len(wrist) != len(t):
        raise ValueError(
            f"t has {len(t)} time stamps but wrist has {len(wrist)} samples; "
            "they must match one to one"
        )
    if all(w is None for w in wrist):
        raise ValueError("wrist is never seen (every sample is null)")


def check_object_names(names: Any, limits: Limits | None) -> None:
    """Every name is an object the models know; ValueError naming the unknown ones."""
    if limits is None:
        return
    unknown = sorted(set(names) - set(limits.objects))
    if unknown:
        raise ValueError(f"unknown objects {unknown}; the models know {list(limits.objects)}")


_NAME = r"^[A-Za-z][A-Za-z0-9_\-]*$"
ObjectName = Annotated[str, Field(pattern=_NAME, max_length=32)]


def _check_objects(objects: dict[str, list[float]]) -> dict[str, list[float]]:
    if not objects:
        raise ValueError("objects must name at least one object, e.g. {'LO': [x, y, z]}")
    return objects


class RecognizeRequest(BaseModel):
    """An observed wrist trajectory and the object positions, for batch recognition."""

    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={
            "examples": [
                {
                    "t": [0.0, 0.01, 0.02],
                    "wrist": [[0.5, 0.1, 0.2], None, [0.49, 0.1, 0.2]],
                    "objects": {"LO": [0.0, -0.15, 0.0], "RO": [0.0, 0.15, 0.0]},
                    "threshold": 4,
                }
            ]
        },
    )

    t: list[Time] = Field(
        min_length=2,
        description="Time stamps (s), strictly increasing, spanning at most 60 s "
        "(`Settings.max_trajectory_s`), at most 6000 of them (`max_request_samples`).",
    )
    wrist: list[Vec3 | None] = Field(
        description="Wrist marker [x, y, z] (m) per time stamp; null where it was not seen."
    )
    objects: dict[ObjectName, Vec3] = Field(
        description="Object name → centre [x, y, z] (m); names the models know (LO, RO)."
    )
    threshold: Number = Field(4.0, ge=1, le=1e6, description="Υ (the paper's 4).")
    include_rollouts: StrictBool = Field(
        True, description="Return the hypotheses' mental simulations."
    )

    @field_validator("objects")
    @classmethod
    def _objects(cls, v: dict[str, list[float]], info: ValidationInfo) -> dict[str, list[float]]:
        _check_objects(v)
        check_object_names(v, _limits(info))
        return v

    @field_validator("t")
    @classmethod
    def _times(cls, v: list[float], info: ValidationInfo) -> list[float]:
        check_times(v, _limits(info))
        return v

    @field_validator("wrist")
    @classmethod
    def _wrist(cls, v: list[list[float] | None], info: ValidationInfo) -> list[list[float] | None]:
        check_wrist(info.data.get("t"), v)  # t is absent from data when it was invalid
        return v

    def arrays(self) -> tuple[Array, Array, dict[str, Array]]:
        """(t (n,), wrist (n, 3) with NaN rows where not seen, objects name → (3,))."""
        t = np.asarray(self.t, dtype=float)
        gap = (math.nan,) * 3
        samples = itertools.chain.from_iterable(gap if w is None else w for w in self.wrist)
        wrist = np.fromiter(samples, float, count=3 * len(self.wrist)).reshape(-1, 3)
        objects = {k: np.asarray(v, dtype=float) for k, v in self.objects.items()}
        return t, wrist, objects


class ErrorOut(BaseModel):
    """An error other than a validation error: what went wrong, in a sentence."""

    detail: str


class FieldError(BaseModel):
    """One problem of a request, at ``loc`` (e.g. ``["body", "wrist", 3]``)."""

    loc: list[str | int]
    msg: str
    type: str


class ValidationErrorOut(BaseModel):
    """A 422: every problem found in the request."""

    detail: list[FieldError]


def error_responses(*codes: int) -> dict[int | str, dict[str, Any]]:
    """OpenAPI ``responses`` of a route for these error status codes."""
    meaning = {
        400: "Malformed request (e.g. an invalid Content-Length)",
        404: "No such resource",
        409: "The resource is in a state that does not allow this",
        429: "Every session slot is taken: retry after `Retry-After` seconds",
        413: "Request body over `Settings.max_body_bytes`",
        415: "The body's Content-Type is not the route's (application/json, or text/csv)",
        422: "Invalid request: each problem named with its location",
        503: "Not available now (starting, full, or a worker stopped)",
        504: "The computation took longer than its deadline",
    }
    return {
        code: {
            "model": ValidationErrorOut if code == 422 else ErrorOut,
            "description": meaning[code],
        }
        for code in codes
    }


class DecisionOut(BaseModel):
    """The recognizer's decision: rs_top1 / rs_top2 exceeded Υ."""

    action: str
    object: str
    label: str = Field(description="The paper's notation, e.g. R(LO).")
    t: float = Field(description="Time stamp (s) of the sample that triggered it.")
    fraction: float | None = Field(
        description="(t − onset) / (end − onset) of the movement (speed rule), or null."
    )
    late: bool | None = Field(
        description="Decided after the movement's end (fraction > 1): not a success under "
        "the paper's protocol, where the observation ends with the movement; null while "
        "the movement's end is not known."
    )


class RolloutsOut(BaseModel):
    """The hypotheses' mental simulations (eq. 5 from the first observed state)."""

    t0: float = Field(description="Onset time (s): the simulations start here.")
    dt: float = Field(description="Step (s) between simulated positions.")
    positions: list[list[Vec3]] = Field(description="Shape (n_steps, n_hypotheses, 3).")


class RecognizeResponse(BaseModel):
    """Everything the recognizer computed over the trajectory."""

    labels: list[str] = Field(description="Hypotheses, actions outer and objects inner.")
    decision: DecisionOut | None
    onset_time: float | None = Field(description="When the mental simulation started (s).")
    movement: tuple[float, float] | None = Field(
        description="Onset and end (s) of the movement by the speed rule, if it moves."
    )
    t: list[float] = Field(description="Time stamps of the rows of signals.")
    signals: list[list[float]] = Field(description="rs after each sample, shape (n, 8).")
    rollouts: RolloutsOut | None


class ActionOut(BaseModel):
    """One learned CLP."""

    name: str
    goal_offset: list[float] = Field(description="Mean end point relative to the object (m).")
    n_demonstrations: int
    mean_duration: float
    epochs: int
    validation_nmse: float


class ModelsOut(BaseModel):
    """The loaded model set."""

    dataset: str
    actions: list[str]
    objects: list[str]
    labels: list[str]
    dims: int
    dt: float
    onset_speed: float = Field(description="Speed (m/s) that marks the start of a movement.")
    length_scale: float
    per_action: list[ActionOut]
    default_objects: dict[str, list[float]] = Field(
        description="Object positions of the game's scene (m)."
    )


class StartState(BaseModel):
    """Initial hand state of a generated trajectory."""

    model_config = ConfigDict(extra="forbid")

    x: Vec3 = Field(description="Start position (m).")
    v: Vec3 = Field(default_factory=lambda: [0.0, 0.0, 0.0], description="Start velocity (m/s).")


class GenerateRequest(BaseModel):
    """Generate a trajectory with a learned CLP (eq. 5), open loop."""

    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={
            "examples": [{"action": "R", "object": "LO", "start": {"x": [0.4, 0.0, 0.1]}}]
        },
    )

    action: str = Field(description="A learned action, e.g. R.")
    object: ObjectName | Vec3 = Field(description="An object name of the scene or [x, y, z].")
    start: StartState
    duration: Number = Field(3.0, gt=0, le=30, description="Seconds.")


class GenerateResponse(BaseModel):
    """A generated trajectory."""

    action: str
    goal: list[float]
    dt: float
    t: list[float]
    x: list[list[float]]
    v: list[list[float]]
    wf: list[float] = Field(description="The weighting factor w_f (eq. 7) over time.")


class SessionCreate(BaseModel):
    """A game driven over the WebSocket (the headless client's)."""

    model_config = ConfigDict(extra="forbid")

    objects: dict[ObjectName, Vec3] | None = Field(
        None, description="Object positions; default: the scene's."
    )
    threshold: Number | None = Field(None, ge=1, le=1e6, description="Υ.")
    events_every: Integer = Field(
        1, ge=1, le=1000, description="Send the signals and robot state every n samples."
    )

    @field_validator("objects")
    @classmethod
    def _objects(cls, v: dict[str, list[float]] | None) -> dict[str, list[float]] | None:
        if v is None:
            return v
        if set(v) != {"LO", "RO"}:
            raise ValueError(f"the game's objects are LO and RO, got {sorted(v)}")
        if not v["LO"][1] < v["RO"][1]:
            raise ValueError("LO must be on the actor's left of RO (smaller y)")
        return v


class ReplayRequest(BaseModel):
    """Replay a recording in a browser's (clocked) session, in real time."""

    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={"examples": [{"recording": "paper-protocol/test/R_LO_03"}]},
    )

    recording: str = Field(description="<dataset>/<name>, as listed by GET /api/recordings.")
    speed: Number = Field(1.0, ge=0.25, le=4, description="Speed multiplier (§VI).")
    occlusion: Literal["none", "begin", "middle", "end"] = "none"
    occluded_fraction: Number = Field(0.0, ge=0, lt=1, description="Hidden fraction (§V).")


class ProcessOut(BaseModel):
    """The process a game runs in (absent when games are threads of the server)."""

    pid: int | None = Field(description="The game process's id.")
    restarts: int = Field(
        description="Times the game's process stopped and was replaced by a fresh game."
    )
    scheduling: str = Field(
        description="How it is scheduled: `SCHED_RR 10` (real time), or normal priority and why."
    )


class SessionOut(BaseModel):
    """A game session."""

    id: str
    kind: Literal["viewer", "api"]
    created: float = Field(description="Unix time.")
    idle_s: float
    phase: str
    robot_phase: str
    actor: str
    threshold: float
    objects: dict[str, list[float]]
    score: ScoreOut
    ticks: int
    late_ticks: int = Field(description="Ticks that overran their 10-ms slot (or were skipped).")
    sim_resets: int = Field(
        description="Times the simulation was reset after a fault (NaN or unstable state)."
    )
    loop: dict[str, float] = Field(description="Loop timing: late fraction, tick percentiles.")
    last_decision: DecisionOut | None
    last_cycle: dict[str, Any] | None = Field(description="How the last reach went.")
    process: ProcessOut | None = Field(
        None, description="The game's own process (None: a thread of the server's)."
    )


class SessionList(BaseModel):
    """How many sessions are open, and the capacity.

    Not the sessions themselves: a session's id is the only key to it, known
    to the client that opened it (its browser page or ``POST /api/sessions``).
    """

    max_sessions: int
    open: int
    viewer: int = Field(description="Browser games.")
    api: int = Field(description="Games driven over the WebSocket.")


class RecordingOut(BaseModel):
    """A recording the game can replay."""

    dataset: str
    name: str
    split: str = Field(description="train or test; upload for an uploaded recording.")
    action: str | None = Field(description="None for an unlabelled upload.")
    object: str | None
    label: str | None


def finite_or_none(value: float | None) -> float | None:
    """None for None and NaN (JSON has no NaN)."""
    if value is None or not math.isfinite(value):
        return None
    return float(value)
