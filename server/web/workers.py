"""``POST /api/recognize`` off the server's interpreter: the request body in, the response out.

Recognizing a trajectory is CPU-bound (a few milliseconds for 2 s at
100 Hz). Run in the server process it would hold the GIL against the 100-Hz
game loops and use one core. A small pool of worker processes (spawned, each
loading the model set from disk once) runs it beside them.

The server process only moves bytes: it hands a worker the raw JSON body and
returns the worker's status and JSON bytes as they are, so parsing,
validation, recognition and serialization all happen in the worker. Each
worker holds one end of a socket pair; a message is a 4-byte big-endian
length and the bytes (a reply also has a 2-byte status first), so a request
costs the server process two small socket writes and reads on its event loop
and no thread hand-off or pickling.

A worker that dies or overruns ``timeout_s`` is replaced; its request gets a
503 or 504 with a message saying so.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import gc
import logging
import multiprocessing
import os
import shutil
import signal
import socket
import struct
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import orjson
from numpy.typing import NDArray
from pydantic import ValidationError

from clp.evaluation import decision_fraction, decision_summary, movement_bounds
from clp.learning import ModelSet
from clp.recognition import RecognitionConfig, recognize
from server.web.schemas import Limits

Array = NDArray[np.float64]

logger = logging.getLogger(__name__)

_LENGTH = struct.Struct(">I")
_REPLY = struct.Struct(">HI")


def recognition_response(
    model_set: ModelSet,
    t: Array,
    wrist: Array,
    objects: dict[str, Array],
    threshold: float,
    include_rollouts: bool,
) -> bytes:
    """The JSON body of ``POST /api/recognize`` (see ``server.web.schemas.RecognizeResponse``)."""
    result = recognize(model_set, t, wrist, objects, RecognitionConfig(threshold=threshold))
    try:
        movement: tuple[float, float] | None = movement_bounds(t, wrist, model_set)
    except ValueError:  # the hand never moved by the speed rule
        movement = None
    decision = None
    if result.decision is not None:
        d = result.decision
        fraction = None if movement is None else decision_fraction(d.t, *movement)
        decision = decision_summary(d, fraction)
    rollouts = None
    if include_rollouts and result.onset_time is not None:
        rollouts = {
            "t0": result.onset_time,
            "dt": result.rollout_dt,
            "positions": np.round(result.rollouts, 5),
        }
    out: dict[str, Any] = {
        "labels": list(result.labels),
        "decision": decision,
        "onset_time": result.onset_time,
        "movement": None if movement is None else list(movement),
        "t": np.ascontiguousarray(result.t),
        "signals": np.round(result.signals, 6),
        "rollouts": rollouts,
    }
    return orjson.dumps(out, option=orjson.OPT_SERIALIZE_NUMPY)


def warm_up(model_set: ModelSet) -> None:
    """Run every learned forcing term once, so that compiling or loading its kernels
    happens now and not in the first tick of a game."""
    t = np.arange(60, dtype=np.float64) * model_set.primitive.dt
    x = np.zeros((60, model_set.dims))
    x[:, 0] = 0.4 - 0.3 * np.clip(t - 0.1, 0, None)
    objects = {name: np.zeros(model_set.dims) for name in model_set.objects}
    recognize(model_set, t, x, objects)


def _error(detail: object) -> bytes:
    return orjson.dumps({"detail": detail})


def request_limits(model_set: ModelSet, max_samples: int, max_duration_s: float) -> Limits:
    """What ``POST /api/recognize`` accepts with this model set and these settings."""
    return Limits(max_samples, max_duration_s, tuple(model_set.objects), tuple(model_set.actions))


def handle_recognize(model_set: ModelSet, body: bytes, limits: Limits) -> tuple[int, bytes]:
    """Status and JSON body of ``POST /api/recognize`` for a raw request body.

    Validation errors are 422 in FastAPI's shape (``detail``: a list of
    ``loc``, ``msg``, ``type``, with ``loc`` starting at ``body``).
    """
    from server.web.schemas import RecognizeRequest

    try:
        request = RecognizeRequest.model_validate_json(body, context={"limits": limits})
    except ValidationError as e:
        errors = e.errors(include_url=False, include_context=False, include_input=False)
        for err in errors:
            err["loc"] = ("body", *err["loc"])
        return 422, _error(errors)
    if model_set.dims != 3:
        msg = f"the models are {model_set.dims}-D; wrist samples are 3-D"
        return 422, _error([{"loc": ["body", "wrist"], "msg": msg, "type": "value_error"}])
    t, wrist, objects = request.arrays()
    # Past validation an exception is the server's fault: the caller makes it a 500.
    content = recognition_response(
        model_set, t, wrist, objects, request.threshold, request.include_rollouts
    )
    return 200, content


def _recv_exactly(sock: socket.socket, n: int) -> bytes | None:
    parts, got = [], 0
    while got < n:
        chunk = sock.recv(min(n - got, 1 << 20))
        if not chunk:
            return None
        parts.append(chunk)
        got += len(chunk)
    return b"".join(parts)


def _worker_main(sock: socket.socket, models_dir: str, limits: Limits, nice: int = 0) -> None:
    """A worker process: load the model set, say ready, then answer requests until EOF.

    It ignores SIGINT and SIGTERM: a Ctrl-C or a service stop signals the
    whole process group, and the server stops its workers itself (it closes
    their sockets); a worker whose server is gone sees the end of its socket
    and exits.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    if nice:  # below the games: their 100-Hz loops come first on busy CPUs
        os.nice(nice)
    from clp.model_io import load_model_set

    model_set = load_model_set(models_dir)
    warm_up(model_set)
    # The compiled kernels leave a large heap of long-lived objects; frozen,
    # the collector's full passes skip them instead of pausing requests.
    gc.collect()
    gc.freeze()
    sock.sendall(_REPLY.pack(0, 0))
    while True:
        head = _recv_exactly(sock, _LENGTH.size)
        if head is None:
            return
        body = _recv_exactly(sock, _LENGTH.unpack(head)[0])
        if body is None:
            return
        try:
            status, content = handle_recognize(model_set, body, limits)
        except Exception as e:  # keep serving; the client gets a 500 naming the error
            logger.exception("recognition failed")
            status, content = 500, _error(f"recognition failed: {type(e).__name__}: {e}")
        sock.sendall(_REPLY.pack(status, len(content)) + content)


class _Worker:
    """One worker process, its socket and the requests it has been sent, in order."""

    def __init__(
        self,
        process: Any,
        sock: socket.socket,
        reader: asyncio.StreamReader,
        writer: asyncio.StreamWriter,
    ) -> None:
        self.process, self.sock, self.reader, self.writer = process, sock, reader, writer
        self.pending: collections.deque[asyncio.Future[tuple[int, bytes]]] = collections.deque()
        self.busy_since = 0.0
        """Loop time at which the worker started on the oldest pending request."""
        self.replies: asyncio.Task[None] | None = None

    def send(self, body: bytes) -> asyncio.Future[tuple[int, bytes]]:
        """Queue a request; the future gets (status, content) when the worker replies."""
        loop = asyncio.get_running_loop()
        future: asyncio.Future[tuple[int, bytes]] = loop.create_future()
        if not self.pending:
            self.busy_since = loop.time()
        self.pending.append(future)
        self.writer.write(_LENGTH.pack(len(body)) + body)
        return future

    def stuck_on(self, future: asyncio.Future[tuple[int, bytes]], seconds: float) -> bool:
        """Whether the worker has been working on this request for ``seconds`` or more."""
        started = self.busy_since
        return (
            bool(self.pending)
            and self.pending[0] is future
            and (asyncio.get_running_loop().time() - started >= seconds)
        )

    async def read_replies(self) -> None:
        """Hand each reply to the oldest waiting request, until the worker's end closes."""
        loop = asyncio.get_running_loop()
        while True:
            head = await self.reader.readexactly(_REPLY.size)
            status, length = _REPLY.unpack(head)
            content = await self.reader.readexactly(length)
            future = self.pending.popleft()
            self.busy_since = loop.time()
            if not future.done():  # a request whose client went away is dropped
                future.set_result((status, content))

    def fail(self, error: BaseException) -> None:
        """Give every request still waiting for this worker the error."""
        while self.pending:
            future = self.pending.popleft()
            if not future.done():
                future.set_exception(error)

    def hang_up(self) -> None:
        """Close our end of the socket now (the worker sees the end and exits)."""
        if self.replies is not None:
            self.replies.cancel()
        # The transport closes its socket on a later loop iteration; shut it down
        # now so that the worker sees the end at once.
        with contextlib.suppress(OSError):
            self.sock.shutdown(socket.SHUT_RDWR)
        self.writer.close()


class RecognitionWorkers:
    """A pool of processes holding the model set; create it with :meth:`start`.

    Requests are pipelined: each worker is sent up to ``depth`` requests
    ahead, so it never waits for the server process to be scheduled between
    two of them; a request goes to the worker with the fewest outstanding.
    A worker that dies fails the requests it had (503) and is replaced,
    retrying with a growing delay if it cannot be; requests wait for a
    replacement up to their deadline.

    Args:
        models_dir: a stored model set the workers load.
        workers: number of processes.
        limits: what a request may hold (:func:`request_limits`).
        timeout_s: each request's deadline (504 after it); a worker that has
            been on one request that long is killed and replaced.
        depth: requests outstanding per worker.
        nice: how much lower than the server's the workers' CPU priority is.
    """

    def __init__(
        self,
        models_dir: Path,
        workers: int,
        limits: Limits,
        timeout_s: float = 60.0,
        depth: int = 2,
        nice: int = 0,
    ) -> None:
        if workers < 1 or depth < 1:
            raise ValueError(f"need workers >= 1 and depth >= 1, got {workers} and {depth}")
        self.models_dir = models_dir
        self.workers = workers
        self.limits = limits
        self.timeout_s = timeout_s
        self.depth = depth
        self.nice = nice
        self._tmp: Path | None = None
        self._context = multiprocessing.get_context("spawn")
        self._slots = asyncio.Semaphore(workers * depth)
        self._ready: list[_Worker] = []
        self._available = asyncio.Event()
        self._tasks: set[asyncio.Task[None]] = set()
        self._replacing = 0
        self._closed = False

    @classmethod
    async def start(
        cls,
        model_set: ModelSet,
        workers: int,
        limits: Limits,
        timeout_s: float = 60.0,
        nice: int = 0,
    ) -> RecognitionWorkers:
        """Spawn the workers and wait until each has loaded the models.

        The workers load the server's own model set, saved to a private
        temporary folder (removed on :meth:`close`), never the folder it was
        loaded from: a worker started later (a replacement) serves the same
        models even if the files on disk have since been changed or damaged.
        """
        from clp.model_io import save_model_set

        tmp = Path(tempfile.mkdtemp(prefix="clp-workers-"))
        models_dir = save_model_set(model_set, tmp / "models")
        pool = cls(models_dir, workers, limits, timeout_s, nice=nice)
        pool._tmp = tmp
        spawns: list[asyncio.Task[_Worker]] = []
        try:
            async with asyncio.TaskGroup() as group:  # one failing stops the others
                spawns.extend(group.create_task(pool._spawn()) for _ in range(workers))
        except BaseException:
            for spawn in spawns:  # those that did start, for close() to stop
                if spawn.done() and not spawn.cancelled() and spawn.exception() is None:
                    pool._add(spawn.result())
            pool.close()
            raise
        for spawn in spawns:
            pool._add(spawn.result())
        logger.info("%d recognition workers ready (models %s)", workers, models_dir)
        return pool

    async def _spawn(self) -> _Worker:
        ours, theirs = socket.socketpair()
        process = self._context.Process(
            target=_worker_main,
            args=(theirs, str(self.models_dir), self.limits, self.nice),
            name="clp-recognize",
            daemon=True,
        )
        try:
            process.start()
        finally:
            theirs.close()
        try:
            reader, writer = await asyncio.open_connection(sock=ours, limit=1 << 20)
            try:
                await asyncio.wait_for(reader.readexactly(_REPLY.size), timeout=300)
            except BaseException:
                writer.close()
                raise
        except BaseException as e:
            ours.close()
            process.kill()
            await asyncio.to_thread(process.join, 5)
            if isinstance(e, Exception):
                raise RuntimeError(
                    f"a recognition worker did not start (exit code {process.exitcode})"
                ) from e
            raise
        worker = _Worker(process, ours, reader, writer)
        worker.replies = self._task(self._serve(worker))
        return worker

    def _task(self, coroutine: Any) -> asyncio.Task[None]:
        task = asyncio.get_running_loop().create_task(coroutine)
        self._tasks.add(task)  # keep a reference until it finishes
        task.add_done_callback(self._tasks.discard)
        return task

    async def _serve(self, worker: _Worker) -> None:
        """Read the worker's replies; when it dies, fail what it had and replace it."""
        try:
            await worker.read_replies()
        except (OSError, asyncio.IncompleteReadError):
            if self._closed:
                return
            await asyncio.to_thread(worker.process.join, 5)
            code = worker.process.exitcode
            worker.fail(ConnectionError(f"the recognition worker stopped (exit code {code})"))
            logger.warning("a recognition worker stopped (exit code %s): replacing it", code)
            self._replace(worker)

    def _watch(self, worker: _Worker, future: asyncio.Future[tuple[int, bytes]]) -> None:
        """Replace the worker once it has been on this abandoned request for ``timeout_s``.

        The request's own deadline may have run out first (it waited for a worker, or
        behind others in this one): it is checked again when it could be stuck.
        """
        if self._closed or worker not in self._ready or future not in worker.pending:
            return  # answered (and dropped), or the worker is already gone
        if worker.stuck_on(future, self.timeout_s):
            self._replace(worker)
            return
        loop = asyncio.get_running_loop()
        delay = self.timeout_s
        if worker.pending[0] is future:
            delay -= loop.time() - worker.busy_since
        loop.call_later(max(delay, 0.0) + 0.01, self._watch, worker, future)

    def _add(self, worker: _Worker) -> None:
        self._ready.append(worker)
        self._available.set()

    def _replace(self, worker: _Worker) -> None:
        """Take the worker out, kill it (reaped off the loop) and start a replacement."""
        if worker not in self._ready:
            return  # already replaced
        self._ready.remove(worker)
        if not self._ready:
            self._available.clear()
        worker.hang_up()
        with contextlib.suppress(OSError):
            worker.process.kill()
        self._task(asyncio.to_thread(worker.process.join, 5))
        worker.fail(ConnectionError("the recognition worker was stopped"))
        if not self._closed:
            self._replacing += 1  # now: a request arriving next waits for it
            self._task(self._respawn())

    async def _respawn(self) -> None:
        try:
            delay = 0.5
            while not self._closed:
                try:
                    self._add(await self._spawn())
                    return
                except Exception:
                    logger.exception("could not start a recognition worker; retry in %g s", delay)
                    await asyncio.sleep(delay)
                    delay = min(2 * delay, 30.0)
        finally:
            self._replacing -= 1

    async def recognize(self, body: bytes) -> tuple[int, bytes]:
        """Status and JSON bytes of ``POST /api/recognize`` for this raw body."""
        loop = asyncio.get_running_loop()
        deadline = loop.time() + self.timeout_s
        late = 504, _error(f"recognition took longer than {self.timeout_s:g} s")
        if self._closed:
            return 503, _error("the server is shutting down")
        try:
            await asyncio.wait_for(self._slots.acquire(), self.timeout_s)
        except TimeoutError:
            return late
        try:
            while not self._ready:  # one is being replaced: wait for it
                if not self._replacing:
                    return 503, _error("no recognition worker is running (see the server log)")
                try:
                    await asyncio.wait_for(self._available.wait(), deadline - loop.time())
                except TimeoutError:
                    return late
            worker = min(self._ready, key=lambda w: len(w.pending))
            future = worker.send(body)
            try:
                # On a timeout or a cancelled request the future is cancelled and
                # the worker's reply, when it comes, dropped.
                return await asyncio.wait_for(future, max(deadline - loop.time(), 0.0))
            except TimeoutError:
                self._watch(worker, future)
                return late
            except OSError as e:  # the worker died with this request (see _serve)
                return 503, _error(f"{e}; retry")
        finally:
            self._slots.release()

    def close(self) -> None:
        """Stop the workers (and remove a temporary model copy)."""
        self._closed = True
        for task in list(self._tasks):
            task.cancel()
        workers, self._ready = self._ready, []
        self._available.clear()
        for worker in workers:
            worker.hang_up()  # each sees the end of its socket and exits
        for worker in workers:
            worker.process.join(5)
            if worker.process.is_alive():
                worker.process.kill()
                worker.process.join(5)
            worker.fail(ConnectionError("the recognition workers were stopped"))
        if self._tmp is not None:
            shutil.rmtree(self._tmp, ignore_errors=True)
