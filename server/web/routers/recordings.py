"""``GET /api/recordings``: what the game can replay; ``POST /api/recordings``: upload one;
``DELETE /api/recordings/uploads/{name}``: remove an upload."""

from __future__ import annotations

import logging

from fastapi import APIRouter, HTTPException, Path, Query, Request, Response
from starlette.concurrency import run_in_threadpool
from starlette.requests import ClientDisconnect

from server.game.catalogue import CatalogueEntry
from server.game.uploads import UploadConflict, UploadsFull, UploadTooLarge
from server.web.routers.deps import State, invalid
from server.web.schemas import ErrorOut, RecordingOut, error_responses

logger = logging.getLogger(__name__)
router = APIRouter(prefix="/api", tags=["recordings"])

#: HTTP status of each refusal of the upload store (any other ValueError: 422).
#: A full store is a 409 (the client can do nothing but wait for room), not a 5xx.
_STATUS = {UploadTooLarge: 413, UploadConflict: 409, UploadsFull: 409}


def _out(e: CatalogueEntry) -> RecordingOut:
    return RecordingOut(
        dataset=e.dataset,
        name=e.name,
        split=e.split,
        action=e.action,
        object=e.object,
        label=e.label,
    )


@router.get(
    "/recordings",
    response_model=list[RecordingOut],
    summary="Replayable recordings",
    responses=error_responses(503),
)
def list_recordings(state: State, split: str | None = None) -> list[RecordingOut]:
    """Recordings of the data sets under ``recordings/`` (test split first), then uploads."""
    return [_out(e) for e in state.catalogue.ordered() if split is None or e.split == split]


async def _read_body(request: Request, limit: int) -> bytes:
    """The request body, read as it streams in; 413 as soon as it exceeds ``limit`` bytes."""
    too_large = HTTPException(413, f"the recording has more than the limit of {limit} bytes")
    declared = request.headers.get("content-length", "")
    if declared.isdigit() and int(declared) > limit:
        raise HTTPException(
            413, f"the recording has {declared} bytes, more than the limit of {limit} bytes"
        )
    chunks: list[bytes] = []
    size = 0
    try:
        async for chunk in request.stream():
            size += len(chunk)
            if size > limit:
                raise too_large
            chunks.append(chunk)
    except ClientDisconnect:
        raise HTTPException(400, "the client left before sending the whole recording") from None
    return b"".join(chunks)


@router.post(
    "/recordings",
    status_code=201,
    response_model=RecordingOut,
    summary="Upload a recording",
    openapi_extra={  # the body is read raw, so FastAPI cannot describe it
        "requestBody": {
            "required": True,
            "content": {"text/csv": {"schema": {"type": "string"}}},
        }
    },
    responses={
        **error_responses(400, 409, 413, 422, 503),
        409: {"model": ErrorOut, "description": "That name is taken, or the store is full"},
        507: {"model": ErrorOut, "description": "The disk refused the write"},
    },
)
async def upload_recording(
    request: Request,
    state: State,
    name: str = Query(
        description="File name: 1-64 of A-Z a-z 0-9 _ - (and .csv).",
        pattern=r"^[A-Za-z0-9_-]{1,64}(\.[cC][sS][vV])?$",
    ),
) -> RecordingOut:
    """Store a recording CSV sent as the raw body (``text/csv``), as ``uploads/<name>``."""
    store = state.uploads
    if store is None:
        raise HTTPException(503, "this server keeps no uploads")
    body = await _read_body(request, store.max_bytes)
    try:
        entry = await run_in_threadpool(store.save, name, body)
    except ValueError as exc:
        status = _STATUS.get(type(exc))
        if status is None:
            raise invalid(("body",), str(exc)) from None
        raise HTTPException(status, str(exc)) from None
    except OSError as exc:  # e.g. the disk is full; the store wrote nothing visible
        logger.error("storing upload %r: %s", name, exc)
        raise HTTPException(507, "the server could not store the recording") from None
    return _out(entry)


@router.delete(
    "/recordings/uploads/{name}",
    status_code=204,
    summary="Remove an uploaded recording",
    responses={
        **error_responses(404, 422, 503),
        507: {"model": ErrorOut, "description": "The disk refused the removal"},
    },
)
async def delete_upload(
    state: State,
    name: str = Path(
        description="The upload's name, without .csv (as listed under the data set uploads).",
        pattern=r"^[A-Za-z0-9_-]{1,64}$",
    ),
) -> Response:
    """Remove ``uploads/<name>``: it is no longer listed or replayable, and its name is free.

    A replay already playing it goes on to its end (it holds its own copy).
    """
    store = state.uploads
    if store is None:
        raise HTTPException(503, "this server keeps no uploads")
    try:
        await run_in_threadpool(store.delete, name)
    except ValueError as exc:
        raise HTTPException(404, str(exc)) from None
    except OSError as exc:
        logger.error("deleting upload %r: %s", name, exc)
        raise HTTPException(507, "the server could not remove the recording") from None
    return Response(status_code=204)
