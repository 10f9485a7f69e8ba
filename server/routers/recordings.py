"""``GET /api/recordings``: what the game can replay."""

from __future__ import annotations

from fastapi import APIRouter

from server.routers.deps import State
from server.schemas import RecordingOut

router = APIRouter(prefix="/api", tags=["recordings"])


@router.get("/recordings", response_model=list[RecordingOut], summary="Replayable recordings")
def list_recordings(state: State, split: str | None = None) -> list[RecordingOut]:
    """Labelled recordings of the data sets under ``recordings/`` (test split first)."""
    return [
        RecordingOut(
            dataset=e.dataset,
            name=e.name,
            split=e.split,
            action=e.action,
            object=e.object,
            label=e.label,
        )
        for e in state.catalogue.ordered()
        if split is None or e.split == split
    ]
