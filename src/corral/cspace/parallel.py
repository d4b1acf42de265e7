"""Executors for the independent (slice, district) tasks of a C-space build.

Every executor runs ``fn(shared, item)`` for each item and returns the results **in item
order**, so a build gives the same cells in the same order whatever runs it:

- :class:`SerialExecutor`: in this process, one task after the other.
- :class:`ProcessExecutor`: this process and a local process pool (``concurrent.futures``),
  ``workers`` processes in all, tasks in chunks of consecutive items. The shared data
  (obstacles, districts, abstraction, ...) reaches each pool process once, through the
  pool's initializer, not once per task.
- :class:`DaskExecutor`: a Dask distributed cluster (``tcp://HOST:PORT`` or a ``Client``);
  the shared data is scattered to every worker once. Needs the ``dask`` extra and the same
  corral on the workers (checked: :func:`code_fingerprint`).
- :class:`AutoExecutor`: serial first; when the first tasks show that the rest would take
  long enough to pay for a pool, hands the rest to a :class:`ProcessExecutor`.

``fn`` must be a module-level function (it is pickled by reference) and deterministic.
"""

from __future__ import annotations

import functools
import hashlib
import logging
import math
import multiprocessing
import os
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from ..errors import ScenarioError
from ..limits import DEFAULT_LIMITS

__all__ = [
    "Executor",
    "SerialExecutor",
    "ProcessExecutor",
    "DaskExecutor",
    "AutoExecutor",
    "available_cpus",
    "check_dask_address",
    "make_executor",
]

log = logging.getLogger(__name__)
Progress = Callable[[int, int], None]
TaskFn = Callable[[Any, Any], Any]

#: Seconds of serial work :class:`AutoExecutor` measures before deciding.
AUTO_PROBE_SECONDS = 0.5
#: Estimated remaining serial seconds above which :class:`AutoExecutor` starts a pool. A
#: forked pool of 2 starts and stops in 0.025-0.06 s (forkserver 0.1-0.2 s warm, 0.8-2 s
#: cold; spawn 1.6-5 s) and costs +25-30 % CPU, measured on the 2-core development machine
#: (benchmarks/parallel.py, docs/performance.md): 2 s of remaining work leaves a clear gain.
AUTO_MIN_PARALLEL_SECONDS = 2.0


def available_cpus() -> int:
    """CPUs this process may run on (affinity-aware where the OS tells)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - macOS, Windows
        return max(1, os.cpu_count() or 1)


class Executor(Protocol):
    """Runs ``fn(shared, item)`` for every item; results in item order."""

    def map(self, fn: TaskFn, shared: Any, items: Sequence[Any],
            progress: Progress | None = None) -> list[Any]: ...

    @property
    def description(self) -> str: ...


def _chunks(n: int, chunks: int) -> list[list[int]]:
    """Item indices split into ``chunks`` runs of consecutive items, sizes differing by <= 1.

    Consecutive (slice, district) tasks share their slice, so a worker's memoised C-obstacle
    rows of that slice serve the next districts too (interleaved chunks lost that: +28 % CPU
    on the warehouse benchmark); there are enough chunks per worker to balance the load.
    """
    chunks = max(1, min(n, chunks))
    q, r = divmod(n, chunks)
    out, start = [], 0
    for j in range(chunks):
        size = q + (1 if j < r else 0)
        out.append(list(range(start, start + size)))
        start += size
    return out


@dataclass(frozen=True)
class SerialExecutor:
    """Run every task in this process, in order."""

    @property
    def description(self) -> str:
        return "serial"

    def map(self, fn: TaskFn, shared: Any, items: Sequence[Any],
            progress: Progress | None = None) -> list[Any]:
        out = []
        for i, it in enumerate(items):
            out.append(fn(shared, it))
            if progress is not None:
                progress(i + 1, len(items))
        return out


# -- process pool --------------------------------------------------------------------------

_WORKER_STATE: tuple[TaskFn, Any] | None = None


def _init_worker(fn: TaskFn, shared: Any) -> None:
    global _WORKER_STATE
    _WORKER_STATE = (fn, shared)


def _run_chunk(items: list[Any]) -> list[Any]:
    assert _WORKER_STATE is not None, "worker not initialised"
    fn, shared = _WORKER_STATE
    return [fn(shared, it) for it in items]


def _mp_context(start_method: str | None):
    """``fork`` where it is safe (POSIX, not macOS, no other thread alive), else forkserver.

    Fork starts a pool of 2 in ~0.05 s and shares the parent's memory; with other threads
    alive (a Dask client, a progress-bar monitor) forking can deadlock, so then forkserver.
    """
    if start_method is not None:
        return multiprocessing.get_context(start_method)
    methods = multiprocessing.get_all_start_methods()
    if "fork" in methods and sys.platform != "darwin" and threading.active_count() == 1:
        return multiprocessing.get_context("fork")
    if "forkserver" in methods:
        ctx = multiprocessing.get_context("forkserver")
        ctx.set_forkserver_preload(["corral.cspace.build"])
        return ctx
    return multiprocessing.get_context("spawn")  # pragma: no cover - Windows


#: Chunks queued per pool process of :class:`ProcessExecutor` ahead of the one it runs, so
#: that it never waits for the calling process, which hands out chunks between its own.
QUEUED_PER_WORKER = 2


@dataclass(frozen=True)
class ProcessExecutor:
    """``workers`` processes in all: this one and a local pool of ``workers - 1``.

    The calling process runs chunks too (the last ones first, the pool the first ones): it
    would otherwise only wait, and one process fewer is one copy fewer of the interpreter,
    the libraries and the compiled kernels (~100-200 MiB on a map), and its results need no
    pickling. Which process runs a chunk changes nothing: the same function on the same items,
    results in item order.

    Parameters
    ----------
    workers : int
        Processes in all, this one included (2: one pool process).
    chunks_per_worker : int
        Tasks are sent in ``workers * chunks_per_worker`` chunks of consecutive tasks.
    start_method : str, optional
        ``"fork"``, ``"forkserver"`` or ``"spawn"``; default: see :func:`_mp_context`.
    """

    workers: int
    chunks_per_worker: int = 8
    start_method: str | None = None

    @property
    def description(self) -> str:
        return f"{self.workers} processes"

    def map(self, fn: TaskFn, shared: Any, items: Sequence[Any],
            progress: Progress | None = None) -> list[Any]:
        items = list(items)
        n = len(items)
        if n == 0:
            return []
        chunks = _chunks(n, self.workers * self.chunks_per_worker)
        helpers = min(self.workers - 1, len(chunks) - 1)
        if helpers < 1:  # one chunk, or one process: nothing to share
            return SerialExecutor().map(fn, shared, items, progress)
        out: list[Any] = [None] * n
        done = 0

        def place(ch: list[int], results: list[Any]) -> None:
            nonlocal done
            for i, r in zip(ch, results, strict=True):
                out[i] = r
            done += len(ch)
            if progress is not None:
                progress(done, n)

        todo = deque(chunks)
        ctx = _mp_context(self.start_method)
        with ProcessPoolExecutor(max_workers=helpers, mp_context=ctx,
                                 initializer=_init_worker, initargs=(fn, shared)) as pool:
            futs: dict[Any, list[int]] = {}
            try:
                while todo or futs:
                    for f in [f for f in futs if f.done()]:
                        place(futs.pop(f), f.result())
                    while todo and len(futs) < QUEUED_PER_WORKER * helpers:
                        ch = todo.popleft()
                        futs[pool.submit(_run_chunk, [items[i] for i in ch])] = ch
                    if todo:  # this process: the last chunk left
                        ch = todo.pop()
                        place(ch, [fn(shared, items[i]) for i in ch])
                    elif futs:
                        wait(list(futs), return_when=FIRST_COMPLETED)
            except BaseException:
                pool.shutdown(wait=False, cancel_futures=True)
                raise
        return out


# -- dask ----------------------------------------------------------------------------------

@functools.cache
def code_fingerprint() -> str:
    """SHA-256 of corral's version and the source of every module of the package.

    A Dask worker running other corral code (another version, an edited checkout) would give
    other cells; :class:`DaskExecutor` refuses such workers. Read once per process.
    """
    import corral

    root = Path(corral.__file__).resolve().parent
    h = hashlib.sha256(corral.__version__.encode())
    for f in sorted(root.rglob("*.py")):
        h.update(f.relative_to(root).as_posix().encode() + b"\0")
        h.update(f.read_bytes())
    return h.hexdigest()


def _fingerprint_here() -> str:
    """This process's :func:`code_fingerprint` (a seam for tests)."""
    return code_fingerprint()


#: Address schemes of a Dask scheduler (distributed's comm backends).
DASK_SCHEMES = ("tcp", "tls", "ws", "wss", "ucx")


def check_dask_address(address: str) -> str:
    """Refuse a ``--dask`` value that is not ``SCHEME://HOST:PORT`` before connecting.

    Raises
    ------
    ScenarioError
        Naming the value and the expected form.
    """
    from urllib.parse import urlsplit

    form = f"expected {'|'.join(DASK_SCHEMES)}://HOST:PORT, e.g. tcp://127.0.0.1:8786"
    if not isinstance(address, str) or len(address) > 1000:
        raise ScenarioError(f"--dask: not a scheduler address ({form})")
    try:
        u = urlsplit(address)
        port = u.port
    except ValueError as exc:
        raise ScenarioError(f"--dask {address!r}: {exc} ({form})") from None
    if u.scheme not in DASK_SCHEMES or not u.hostname or port is None or u.path not in ("", "/"):
        raise ScenarioError(f"--dask {address!r} is not a scheduler address ({form})")
    return address


def _dask_chunk(items: list[Any], fn: TaskFn, shared: Any) -> list[Any]:
    return [fn(shared, it) for it in items]


@dataclass(frozen=True)
class DaskExecutor:
    """Tasks on a Dask distributed cluster.

    Parameters
    ----------
    address : str, optional
        Scheduler address, ``tcp://HOST:PORT``. A client is opened and closed per ``map``.
    client : distributed.Client, optional
        An open client (used as is, not closed). One of ``address``/``client`` is required.
    chunks_per_worker : int
    timeout : float
        Seconds to wait for the scheduler to accept the connection and answer
        (default: :attr:`corral.limits.Limits.connect_timeout`).
    """

    address: str | None = None
    client: Any = None
    chunks_per_worker: int = 4
    timeout: float = DEFAULT_LIMITS.connect_timeout

    def __post_init__(self) -> None:
        if self.address is not None:
            check_dask_address(self.address)
        if not (self.timeout > 0 and math.isfinite(self.timeout)):
            raise ScenarioError(f"the Dask connect timeout must be a finite number of seconds "
                                f"> 0, got {self.timeout!r}")

    @property
    def description(self) -> str:
        return f"dask {self.address or getattr(self.client, 'scheduler', None) or ''}".strip()

    def _open(self) -> tuple[Any, bool]:
        """The client and whether this call opened it (so must close it)."""
        if self.client is not None:
            return self.client, False
        try:
            from distributed import Client
        except ImportError:
            raise ScenarioError("--dask needs the 'dask' extra: pip install 'corral[dask]'") \
                from None
        # Connect and wait for the scheduler's first answer in a daemon thread with a hard
        # deadline: distributed's own ``timeout`` covers the TCP connect, not a peer that
        # accepts the connection and never answers (Client.__init__ then waits forever).
        box: dict[str, Any] = {}

        def connect() -> None:
            try:
                box["client"] = Client(self.address, timeout=self.timeout)
            except BaseException as exc:  # reported in the caller's thread
                box["error"] = exc

        th = threading.Thread(target=connect, name="corral-dask-connect", daemon=True)
        th.start()
        th.join(self.timeout + 1.0)
        if th.is_alive():
            raise ScenarioError(f"the Dask scheduler {self.address} did not answer within "
                                f"{self.timeout:g} s (is it a Dask scheduler?)")
        exc = box.get("error")
        if isinstance(exc, OSError | TimeoutError | ValueError):
            raise ScenarioError(f"cannot reach the Dask scheduler {self.address}: {exc}") \
                from None
        if exc is not None:
            raise exc
        return box["client"], True

    def map(self, fn: TaskFn, shared: Any, items: Sequence[Any],
            progress: Progress | None = None) -> list[Any]:
        from distributed import as_completed

        items = list(items)
        n = len(items)
        if n == 0:
            return []
        client, owned = self._open()
        try:
            here = _fingerprint_here()
            other = sorted(w for w, f in client.run(code_fingerprint).items() if f != here)
            if other:
                raise ScenarioError(
                    f"Dask worker(s) {', '.join(other)} run other corral code than this process "
                    f"(source fingerprint differs): install the same corral on every worker")
            nworkers = max(1, len(client.scheduler_info().get("workers", {})))
            chunks = _chunks(n, nworkers * self.chunks_per_worker)
            # a fresh key per call (hash=False): a repeated build with a content-hashed key
            # can race the release of the previous call's copy ('lost dependencies')
            [shared_f] = client.scatter([shared], broadcast=True, hash=False)
            futs = client.map(_dask_chunk, [[items[i] for i in ch] for ch in chunks],
                              fn=fn, shared=shared_f, pure=False)
            where = {f.key: ch for f, ch in zip(futs, chunks, strict=True)}
            out: list[Any] = [None] * n
            done = 0
            for f in as_completed(futs):
                ch = where[f.key]
                for i, r in zip(ch, f.result(), strict=True):
                    out[i] = r
                done += len(ch)
                if progress is not None:
                    progress(done, n)
            return out
        finally:
            if owned:
                client.close()


# -- auto ----------------------------------------------------------------------------------

def _offset(progress: Progress | None, done0: int, total: int) -> Progress | None:
    """``progress`` for the tasks after the first ``done0`` of ``total``."""
    if progress is None:
        return None
    return lambda d, _t: progress(done0 + d, total)


@dataclass(frozen=True)
class AutoExecutor:
    """Serial until the first tasks show that a pool pays, then a process pool for the rest.

    After ``probe_seconds`` of serial work, the remaining time is estimated from the mean time
    per task so far; when it exceeds ``min_parallel_seconds`` and more than one CPU is
    available, the remaining tasks go to a :class:`ProcessExecutor`. Results are identical to
    a serial run (same function, same order).
    """

    workers: int = 0  # 0: available_cpus()
    probe_seconds: float = AUTO_PROBE_SECONDS
    min_parallel_seconds: float = AUTO_MIN_PARALLEL_SECONDS

    @property
    def description(self) -> str:
        return f"auto (up to {self.workers or available_cpus()} processes)"

    def map(self, fn: TaskFn, shared: Any, items: Sequence[Any],
            progress: Progress | None = None) -> list[Any]:
        items = list(items)
        n = len(items)
        workers = self.workers or available_cpus()
        out: list[Any] = []
        t0 = time.perf_counter()
        for i, it in enumerate(items):
            out.append(fn(shared, it))
            if progress is not None:
                progress(i + 1, n)
            elapsed = time.perf_counter() - t0
            rest = n - (i + 1)
            if workers > 1 and rest > 1 and elapsed >= self.probe_seconds:
                estimate = elapsed / (i + 1) * rest
                rest_exec: Executor = SerialExecutor()
                if estimate >= self.min_parallel_seconds:
                    log.info("auto: %d tasks left (~%.1f s serial): process pool of %d",
                             rest, estimate, workers)
                    rest_exec = ProcessExecutor(workers)
                # decided once: the rest runs on one executor
                out.extend(rest_exec.map(fn, shared, items[i + 1:], _offset(progress, i + 1, n)))
                return out
        return out


def make_executor(workers: int | str = "auto", dask: str | Any | None = None, *,
                  timeout: float = DEFAULT_LIMITS.connect_timeout) -> Executor:
    """The executor for ``--workers`` / ``--dask``.

    Parameters
    ----------
    workers : int or "auto"
        1: serial; n > 1: a process pool of n; ``"auto"``: :class:`AutoExecutor`.
    dask : str or distributed.Client, optional
        Scheduler address (``tcp://HOST:PORT``) or client; overrides ``workers``.
    timeout : float
        Seconds a Dask scheduler has to accept the connection and answer.
    """
    if dask is not None:
        if isinstance(dask, str):
            return DaskExecutor(address=dask, timeout=timeout)
        return DaskExecutor(client=dask)
    if workers == "auto":
        return AutoExecutor()
    try:
        n = int(workers)
    except (TypeError, ValueError):
        raise ScenarioError(f"--workers must be a positive integer or 'auto', got {workers!r}") \
            from None
    if n < 1:
        raise ScenarioError(f"--workers must be a positive integer or 'auto', got {workers!r}")
    return SerialExecutor() if n == 1 else ProcessExecutor(n)
