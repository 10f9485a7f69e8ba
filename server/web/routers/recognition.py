"""``POST /api/recognize``: batch recognition of a whole observed trajectory (§II.D, §IV)."""

from __future__ import annotations

from fastapi import APIRouter, Request
from fastapi.responses import Response
from starlette.concurrency import run_in_threadpool

from server.web.routers.deps import State
from server.web.schemas import RecognizeRequest, RecognizeResponse, error_responses
from server.web.workers import handle_recognize

router = APIRouter(prefix="/api", tags=["recognition"])

_BODY = {
    "required": True,
    "content": {"application/json": {"schema": RecognizeRequest.model_json_schema()}},
}


@router.post(
    "/recognize",
    response_model=RecognizeResponse,
    summary="Recognize the action in an observed wrist trajectory",
    responses=error_responses(400, 413, 415, 422, 503, 504),
    openapi_extra={"requestBody": _BODY},
)
async def recognize_trajectory(request: Request, state: State) -> Response:
    """Feed the trajectory to the online recognizer sample by sample (causal, as in the game).

    The body is a ``RecognizeRequest``. Returns the decision (if rs_top1 /
    rs_top2 ever exceeded Υ), the eight recognition signals after every sample
    and the hypotheses' mental simulations from the onset.

    While recognition workers run, ``server.web.middleware.RecognizeFastPath``
    relays the raw body to one of them before this route is reached (they
    validate it the same way); this route answers otherwise (``recognize_workers
    = 0``), in the thread pool, and documents the endpoint.
    """
    body = await request.body()
    status, content = await run_in_threadpool(handle_recognize, state.model_set, body, state.limits)
    return Response(content, status_code=status, media_type="application/json")
