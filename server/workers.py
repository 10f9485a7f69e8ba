"""Worker processes for ``POST /api/recognize``: the recognizer off the server's interpreter.

Recognizing a trajectory is CPU-bound Python (tens of milliseconds for 2 s at
100 Hz). Run in the server process it would hold the GIL against the 100-Hz
game loops and use one core; a small pool of worker processes (spawned, each
loading the model set from disk once) runs it beside them. The job returns
the response's JSON bytes, so the serialization happens in the worker too.
"""

from __future__ import annotations

import asyncio
import json
import logging
import multiprocessing
import shutil
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from clp.evaluation import movement_bounds
from clp.learning import ModelSet
from clp.recognition import RecognitionConfig, recognize

Array = NDArray[np.float64]

logger = logging.getLogger(__name__)

_MODEL_SET: ModelSet | None = None


def recognition_response(
    model_set: ModelSet,
    t: Array,
    wrist: Array,
    objects: dict[str, Array],
    threshold: float,
    include_rollouts: bool,
) -> bytes:
    """The JSON body of ``POST /api/recognize`` (see ``server.schemas.RecognizeResponse``)."""
    result = recognize(model_set, t, wrist, objects, RecognitionConfig(threshold=threshold))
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
    if include_rollouts and result.onset_time is not None:
        rollouts = {
            "t0": result.onset_time,
            "dt": result.rollout_dt,
            "positions": np.round(result.rollouts, 5).tolist(),
        }
    out: dict[str, Any] = {
        "labels": list(result.labels),
        "decision": decision,
        "onset_time": result.onset_time,
        "movement": None if movement is None else list(movement),
        "t": result.t.tolist(),
        "signals": np.round(result.signals, 6).tolist(),
        "rollouts": rollouts,
    }
    return json.dumps(out, separators=(",", ":")).encode()


def _init_worker(models_dir: str) -> None:
    global _MODEL_SET
    from clp.model_io import load_model_set

    _MODEL_SET = load_model_set(models_dir)


def _job(
    t: Array, wrist: Array, objects: dict[str, Array], threshold: float, include_rollouts: bool
) -> bytes:
    assert _MODEL_SET is not None, "worker not initialised"
    return recognition_response(_MODEL_SET, t, wrist, objects, threshold, include_rollouts)


def _warm_up() -> bool:
    return _MODEL_SET is not None


class RecognitionWorkers:
    """A pool of processes holding the model set.

    Args:
        model_set: the server's model set.
        models_dir: where it is stored; when it is not (a model set built in
            memory), it is saved to a temporary folder for the workers to load.
        workers: number of processes.
    """

    def __init__(self, model_set: ModelSet, models_dir: Path | None, workers: int) -> None:
        from clp.model_io import model_set_exists, save_model_set

        self._tmp: Path | None = None
        if models_dir is None or not model_set_exists(models_dir):
            self._tmp = Path(tempfile.mkdtemp(prefix="clp-workers-"))
            models_dir = save_model_set(model_set, self._tmp / "models")
        self.workers = workers
        self.pool = ProcessPoolExecutor(
            max_workers=workers,
            mp_context=multiprocessing.get_context("spawn"),
            initializer=_init_worker,
            initargs=(str(models_dir),),
        )
        for future in [self.pool.submit(_warm_up) for _ in range(workers)]:
            future.result(timeout=300)
        logger.info("%d recognition workers ready (models %s)", workers, models_dir)

    async def recognize(
        self,
        t: Array,
        wrist: Array,
        objects: dict[str, Array],
        threshold: float,
        include_rollouts: bool,
    ) -> bytes:
        """Run the job in a worker and return the response's JSON bytes."""
        loop = asyncio.get_running_loop()
        return await loop.run_in_executor(
            self.pool, _job, t, wrist, objects, threshold, include_rollouts
        )

    def close(self) -> None:
        """Stop the workers (and remove a temporary model copy)."""
        self.pool.shutdown(wait=True, cancel_futures=True)
        if self._tmp is not None:
            shutil.rmtree(self._tmp, ignore_errors=True)
