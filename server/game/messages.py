"""What a streamed session is sent: the client → server messages of its WebSocket.

One pydantic model per message, told apart by ``type`` (a message without one
is a :class:`Sample`); :data:`ClientMessage` is their union. The web app
parses the JSON into these (``server.web.routers.sessions.parse_message``,
with the error messages the API documents), the session's loop runs them and
the headless client sends them with :meth:`ClientMessageBase.to_wire`.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field

#: A position in the scene frame (m): [x, y, z].
Position = tuple[float, float, float]


class ClientMessageBase(BaseModel):
    """Frozen; unknown fields are refused."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    def to_wire(self) -> dict[str, Any]:
        """The JSON object sent on the WebSocket."""
        return self.model_dump()


class Sample(ClientMessageBase):
    """One marker sample: the hand at ``wrist`` at time ``t`` (None: not seen)."""

    type: Literal["sample"] = "sample"
    t: float
    wrist: Position | None

    def to_wire(self) -> dict[str, Any]:
        """``{"t", "wrist"}``: a message without ``type`` is a sample."""
        return {"t": self.t, "wrist": None if self.wrist is None else list(self.wrist)}


class Samples(ClientMessageBase):
    """Several samples in one message; the session runs them as :class:`Sample` each."""

    type: Literal["samples"] = "samples"
    t: list[float]
    wrist: list[Position | None]

    def samples(self) -> list[Sample]:
        """One :class:`Sample` per time stamp."""
        return [Sample(t=t, wrist=w) for t, w in zip(self.t, self.wrist, strict=True)]


class Start(ClientMessageBase):
    """A new observation: the recognizer starts afresh, with these objects if given."""

    type: Literal["start"] = "start"
    name: str = "stream"
    label: str | None = None
    """The true label, e.g. ``R(LO)``; it only scores the cycle."""
    objects: dict[Literal["LO", "RO"], Position] | None = None


class End(ClientMessageBase):
    """The actor is done: the cycle closes and the robot finishes and returns."""

    type: Literal["end"] = "end"
    realtime: bool = True
    """Step the robot at the loop's rate (else as fast as it runs)."""


class Threshold(ClientMessageBase):
    """Change Υ (from the next cycle)."""

    type: Literal["threshold"] = "threshold"
    value: float


ClientMessage = Annotated[Sample | Samples | Start | End | Threshold, Field(discriminator="type")]
"""Any message, told apart by ``type``."""

#: What a session's loop runs: a message, with ``samples`` split into samples.
SessionInput = Sample | Start | End | Threshold
