"""``GET /api/models`` and ``POST /api/generate``: the learned CLPs."""

from __future__ import annotations

import numpy as np
from fastapi import APIRouter

from clp.primitive import rollout
from clp.recognition import hypothesis_labels
from server.web.routers.deps import State, invalid
from server.web.schemas import (
    ActionOut,
    GenerateRequest,
    GenerateResponse,
    ModelsOut,
    error_responses,
)

router = APIRouter(prefix="/api", tags=["models"])


@router.get(
    "/models",
    response_model=ModelsOut,
    summary="The loaded model set",
    responses=error_responses(503),
)
def get_models(state: State) -> ModelsOut:
    """The actions, objects and hypotheses of the loaded model set, and what was learned."""
    ms = state.model_set
    return ModelsOut(
        dataset=ms.dataset_name,
        actions=list(ms.actions),
        objects=list(ms.objects),
        labels=hypothesis_labels(ms.actions, ms.objects),
        dims=ms.dims,
        dt=ms.primitive.dt,
        onset_speed=ms.onset_speed,
        length_scale=ms.length_scale,
        per_action=[
            ActionOut(
                name=m.name,
                goal_offset=m.goal_offset.tolist(),
                n_demonstrations=m.n_demonstrations,
                mean_duration=m.mean_duration,
                epochs=m.epochs,
                validation_nmse=m.validation_nmse,
            )
            for m in (ms.models[a] for a in ms.actions)
        ],
        default_objects={k: list(v) for k, v in state.settings.objects.items()},
    )


@router.post(
    "/generate",
    response_model=GenerateResponse,
    summary="Generate a reach with a learned CLP",
    responses=error_responses(400, 413, 415, 422, 503),
)
def generate(body: GenerateRequest, state: State) -> GenerateResponse:
    """Run the action's CLP (eq. 5) open loop from the start state toward its goal on the object."""
    ms = state.model_set
    if body.action not in ms.actions:
        known = list(ms.actions)
        raise invalid(("body", "action"), f"unknown action {body.action!r}; known: {known}")
    if isinstance(body.object, str):
        if body.object not in state.settings.objects:
            raise invalid(
                ("body", "object"),
                f"unknown object {body.object!r}; known: {sorted(state.settings.objects)} "
                "(or give a position [x, y, z])",
            )
        position = np.asarray(state.settings.objects[body.object], dtype=float)
    else:
        position = np.asarray(body.object, dtype=float)
    goal = ms.goal(body.action, position)
    n_steps = int(round(body.duration / ms.primitive.dt))
    x, v, wf = rollout(
        np.asarray(body.start.x, float),
        np.asarray(body.start.v, float),
        goal,
        ms.forcing(body.action),
        ms.primitive,
        n_steps,
    )
    return GenerateResponse(
        action=body.action,
        goal=goal.tolist(),
        dt=ms.primitive.dt,
        t=(np.arange(n_steps + 1) * ms.primitive.dt).tolist(),
        x=x[:, 0].tolist(),
        v=v[:, 0].tolist(),
        wf=wf[:, 0].tolist(),
    )
