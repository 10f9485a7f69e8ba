"""``POST /api/recognize``: batch recognition of a whole observed trajectory (§II.D, §IV)."""

from __future__ import annotations

import json

import numpy as np
from fastapi import APIRouter, HTTPException
from fastapi.responses import Response

from clp.evaluation import movement_bounds
from clp.recognition import RecognitionConfig, recognize
from server.routers.deps import State
from server.schemas import RecognizeRequest, RecognizeResponse

router = APIRouter(prefix="/api", tags=["recognition"])


@router.post(
    "/recognize",
    response_model=RecognizeResponse,
    summary="Recognize the action in an observed wrist trajectory",
    responses={422: {"description": "Malformed trajectory (lengths, shapes, non-finite values)"}},
)
def recognize_trajectory(body: RecognizeRequest, state: State) -> Response:
    """Feed the trajectory to the online recognizer sample by sample (causal, as in the game).

    Returns the decision (if rs_top1 / rs_top2 ever exceeded Υ), the eight
    recognition signals after every sample and the hypotheses' mental
    simulations from the onset.
    """
    model_set = state.model_set
    if len(body.t) > state.settings.max_request_samples:
        raise HTTPException(
            422, f"t has {len(body.t)} samples; at most {state.settings.max_request_samples}"
        )
    t, wrist, objects = body.arrays()
    if wrist.shape[1] != model_set.dims:
        raise HTTPException(422, f"the models are {model_set.dims}-D; wrist samples are 3-D")
    result = recognize(model_set, t, wrist, objects, RecognitionConfig(threshold=body.threshold))
    try:
        movement: tuple[float, float] | None = movement_bounds(t, wrist, model_set)
    except ValueError:
        movement = None
    decision = None
    if result.decision is not None:
        d = result.decision
        fraction = None
        if movement is not None:
            fraction = (d.t - movement[0]) / max(movement[1] - movement[0], 1e-9)
        decision = {
            "action": d.action,
            "object": d.object,
            "label": d.label,
            "t": d.t,
            "fraction": fraction,
        }
    rollouts = None
    if body.include_rollouts and result.onset_time is not None:
        rollouts = {
            "t0": result.onset_time,
            "dt": result.rollout_dt,
            "positions": np.round(result.rollouts, 5).tolist(),
        }
    out = {
        "labels": list(result.labels),
        "decision": decision,
        "onset_time": result.onset_time,
        "movement": None if movement is None else list(movement),
        "t": result.t.tolist(),
        "signals": np.round(result.signals, 6).tolist(),
        "rollouts": rollouts,
    }
    return Response(json.dumps(out, separators=(",", ":")), media_type="application/json")
