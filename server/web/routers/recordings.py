"""``GET /api/recordings``: what the game can replay; ``POST /api/recordings``: upload one;
``DELETE /api/recordings/uploads/{name}``: remove an upload."""

from __future__ import annotations

import asyncio
import logging
import math
import time

import anyio
import anyio.to_thread
from fastapi import APIRouter, HTTPException, Path, Query, Request, Response
from starlette.concurrency import run_in_threadpool
from starlette.requests import ClientDisconnect

from server.game.catalogue import CatalogueEntry
from server.game.uploads import UploadConflict, UploadReader, UploadsFull, UploadTooLarge
from server.web.routers.deps import AppState, State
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


#: Sent with a refusal made before the whole body was read: the connection is closed
#: rather than drained, so that a refused upload costs the server no more bytes.
_CLOSE = {"Connection": "close"}


async def _read_body(request: Request, reader: UploadReader) -> bytes:
    """The request body, checked as it streams in (``UploadReader``): a 413 or 422 at the
    first limit it passes, without reading the rest."""
    declared = request.headers.get("content-length", "")
    if declared.isdigit() and int(declared) > reader.max_bytes:
        raise HTTPException(
            413,
            f"the recording has {declared} bytes, more than the limit of {reader.max_bytes} bytes",
            headers=_CLOSE,
        )
    try:
        async for chunk in request.stream():
            try:
                reader.feed(chunk)
            except ValueError as exc:
                raise _refusal(exc, headers=_CLOSE) from None
    except ClientDisconnect:
        raise HTTPException(400, "the client left before sending the whole recording") from None
    return reader.content()


def _refusal(exc: ValueError, headers: dict[str, str] | None = None) -> HTTPException:
    status = _STATUS.get(type(exc), 422)
    if status == 422:  # shaped as the app's other validation errors
        detail: object = [{"loc": ["body"], "msg": str(exc), "type": "value_error"}]
        return HTTPException(422, detail, headers=headers)
    return HTTPException(status, str(exc), headers=headers)


#: Longest wait for a client's turn to upload; a turn further away gets a 429.
MAX_TURN_WAIT_S = 2.0
#: A 429 for a client over its rate is answered this late, so that a client sending
#: back to back is slowed to a few requests a second whatever it does.
TARPIT_S = 1.0


#: The key of the turn all clients share.
_EVERYONE = "\0everyone"


async def _wait_for_turn(state: AppState, client: str) -> None:
    """Pace the uploads: one client's start at least ``1 / client_uploads_per_s`` apart and
    everyone's at least ``1 / uploads_per_s`` apart; one that comes sooner waits for its
    turn (reading none of its body) if that is within ``MAX_TURN_WAIT_S``, and otherwise
    gets a 429 after ``TARPIT_S``."""
    settings = state.settings
    await _take_turn(state, client, settings.client_uploads_per_s, "this client")
    await _take_turn(state, _EVERYONE, settings.uploads_per_s, "all clients together")


async def _take_turn(state: AppState, key: str, rate: float, who: str) -> None:
    """Wait for ``key``'s next turn at ``rate`` turns a second (see :func:`_wait_for_turn`)."""
    now = time.monotonic()
    turns = state.upload_turns
    if len(turns) > 1000:  # forget the clients whose turn has passed
        for k in [k for k, t in turns.items() if t < now]:
            del turns[k]
    turn = max(now, turns.get(key, now))
    if turn - now > MAX_TURN_WAIT_S:
        await asyncio.sleep(TARPIT_S)
        raise HTTPException(
            429,
            f"too many uploads from {who}: at most {rate:g} a second; try again shortly",
            headers={"Retry-After": str(math.ceil(turn - now)), **_CLOSE},
        )
    turns[key] = turn + 1.0 / rate
    if turn > now:
        await asyncio.sleep(turn - now)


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
        **error_responses(400, 409, 413, 415, 422, 429, 503),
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
    try:
        reader = UploadReader(name, store.max_bytes, store.max_rows)
    except ValueError as exc:
        raise _refusal(exc) from None
    client = request.client.host if request.client is not None else ""
    await _wait_for_turn(state, client)
    if client in state.uploading:
        raise HTTPException(
            429,
            "this client already has an upload in progress; send one at a time",
            headers={"Retry-After": "1", **_CLOSE},
        )
    if len(state.uploading) >= state.settings.max_parallel_uploads:
        raise HTTPException(
            429,
            f"the server is receiving {len(state.uploading)} uploads, its limit; try again shortly",
            headers={"Retry-After": "1", **_CLOSE},
        )
    state.uploading.add(client)
    try:
        body = await _read_body(request, reader)
        entry = await anyio.to_thread.run_sync(store.save, name, body, limiter=state.upload_threads)
    except ValueError as exc:
        raise _refusal(exc) from None
    except OSError as exc:  # e.g. the disk is full; the store wrote nothing visible
        logger.error("storing upload %r: %s", name, exc)
        raise HTTPException(507, "the server could not store the recording") from None
    finally:
        state.uploading.discard(client)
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
