"""``POST /api/recognize``: batch recognition of a whole observed trajectory (§II.D, §IV)."""

from __future__ import annotations

from fastapi import APIRouter, HTTPException
from fastapi.responses import Response
from starlette.concurrency import run_in_threadpool

from server.routers.deps import State
from server.schemas import RecognizeRequest, RecognizeResponse
from server.workers import recognition_response

router = APIRouter(prefix="/api", tags=["recognition"])


@router.post(
    "/recognize",
    response_model=RecognizeResponse,
    summary="Recognize the action in an observed wrist trajectory",
    responses={422: {"description": "Malformed trajectory (lengths, shapes, non-finite values)"}},
)
async def recognize_trajectory(body: RecognizeRequest, state: State) -> Response:
    """Feed the trajectory to the online recognizer sample by sample (causal, as in the game).

    Returns the decision (if rs_top1 / rs_top2 ever exceeded Υ), the eight
    recognition signals after every sample and the hypotheses' mental
    simulations from the onset.
    """
    if len(body.t) > state.settings.max_request_samples:
        raise HTTPException(
            422, f"t has {len(body.t)} samples; at most {state.settings.max_request_samples}"
        )
    if state.model_set.dims != 3:
        raise HTTPException(422, f"the models are {state.model_set.dims}-D; wrist samples are 3-D")
    t, wrist, objects = body.arrays()
    args = (t, wrist, objects, body.threshold, body.include_rollouts)
    if state.workers is not None:
        content = await state.workers.recognize(*args)
    else:
        content = await run_in_threadpool(recognition_response, state.model_set, *args)
    return Response(content, media_type="application/json")
