"""The recognition pool's watch over abandoned requests, on a worker with no process."""

from __future__ import annotations

import asyncio
from pathlib import Path

from server.web.schemas import Limits
from server.web.workers import RecognitionWorkers, _Worker


def _pool_and_worker(timeout_s: float) -> tuple[RecognitionWorkers, _Worker, list[float]]:
    """A pool holding one worker with no process; ``replaced`` gets how long it had been
    on its oldest request when the pool replaced it."""
    pool = RecognitionWorkers(Path("unused"), 1, Limits(10, 10.0, ("O",), ("A",)), timeout_s)
    worker = _Worker(None, None, None, None)  # type: ignore[arg-type]
    pool._ready.append(worker)
    replaced: list[float] = []
    loop = asyncio.get_running_loop()
    pool._replace = lambda w: replaced.append(loop.time() - w.busy_since)  # type: ignore[method-assign]
    return pool, worker, replaced


def test_a_request_whose_deadline_ran_out_before_its_worker_began_it_is_watched():
    """Its worker is replaced once it has been on the request for the timeout, not before."""

    async def main() -> list[float]:
        pool, worker, replaced = _pool_and_worker(timeout_s=0.2)
        loop = asyncio.get_running_loop()
        ahead, late = loop.create_future(), loop.create_future()
        worker.pending.extend([ahead, late])
        worker.busy_since = loop.time()
        pool._watch(worker, late)  # `late` timed out waiting behind `ahead`
        await asyncio.sleep(0.1)
        worker.pending.popleft()  # `ahead` is answered: the worker begins `late`
        worker.busy_since = loop.time()
        await asyncio.sleep(1.0)
        return replaced

    replaced = asyncio.run(main())
    assert len(replaced) == 1 and replaced[0] >= 0.2


def test_an_abandoned_request_answered_in_time_keeps_its_worker():
    async def main() -> list[float]:
        pool, worker, replaced = _pool_and_worker(timeout_s=0.2)
        loop = asyncio.get_running_loop()
        late = loop.create_future()
        worker.pending.append(late)
        worker.busy_since = loop.time() - 0.1  # on it for half the timeout
        pool._watch(worker, late)
        await asyncio.sleep(0.05)
        worker.pending.popleft()  # answered (the reply is dropped)
        await asyncio.sleep(0.5)
        return replaced

    assert asyncio.run(main()) == []
