"""Execution engines: run one function over many jobs, in-process, on local processes or on Dask.

Every engine calls the same ``fn(job)`` and hands each answer to
``on_result(job, value)`` *in the calling process*, as soon as it arrives, so
that storage (which may be a local disk the workers cannot see) stays in one
place. The engines differ only in where ``fn`` runs; none of them changes
what it computes.

Open an engine with :func:`open_engine` (a context manager: it connects to
Dask before the caller writes anything, and disconnects afterwards), then
call its ``run``; :func:`run_jobs` does both.
"""

from __future__ import annotations

import contextlib
import os
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from multiprocessing import get_context
from typing import Any, Protocol, TypeVar

from tqdm import tqdm

from ..core.errors import InputError

J = TypeVar("J")
OnResult = Callable[[Any, Any], None]
Key = Callable[[Any], str]

#: Libraries that would otherwise start one thread per core in *every* worker process.
_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
_DASK_CONNECT_TIMEOUT_S = 10


class JobError(RuntimeError):
    """A job raised; names the job so that it can be rerun alone."""


class Engine(Protocol):
    """Where jobs run."""

    description: str

    def run(self, fn: Callable[[Any], Any], jobs: Sequence[Any], on_result: OnResult, key: Key) -> None:
        """Run ``fn`` over ``jobs`` (submitted in order), calling ``on_result`` as answers arrive."""
        ...


def default_workers() -> int:
    """Cores this process may use (respects CPU affinity, e.g. in containers)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def progress_bar(total: int, initial: int, desc: str, enabled: bool | None = None) -> tqdm:
    """A tqdm bar with ETA on stderr; off unless stderr is a terminal (or ``enabled`` says so)."""
    show = sys.stderr.isatty() if enabled is None else enabled
    return tqdm(total=total, initial=initial, desc=desc, unit="task", file=sys.stderr, disable=not show, smoothing=0.1)


class SerialEngine:
    """Runs every job in this process, in order (``workers=1``: no start-up cost, easy to debug)."""

    description = "this process"

    def run(self, fn: Callable[[Any], Any], jobs: Sequence[Any], on_result: OnResult, key: Key) -> None:
        for job in jobs:
            try:
                value = fn(job)
            except Exception as exc:
                raise JobError(f"job {key(job)} failed: {exc!r}") from exc
            on_result(job, value)


class PoolEngine:
    """A local :class:`~concurrent.futures.ProcessPoolExecutor` of ``workers`` spawned processes."""

    def __init__(self, workers: int) -> None:
        self.workers = workers
        self.description = f"{workers} local processes"

    def run(self, fn: Callable[[Any], Any], jobs: Sequence[Any], on_result: OnResult, key: Key) -> None:
        if not jobs:
            return
        # spawn, not fork: the parent may hold threads (tqdm, BLAS) that fork would copy mid-state.
        ctx = get_context("spawn")
        with _one_thread_per_process():
            pool = ProcessPoolExecutor(
                max_workers=min(self.workers, len(jobs)),
                mp_context=ctx,
                initializer=exit_with_parent,
                initargs=(os.getpid(),),
            )
            pending: dict[Future, Any] = {pool.submit(fn, job): job for job in jobs}
        try:
            for future in as_completed(pending):
                job = pending.pop(future)
                exc = future.exception()
                if exc is not None:
                    raise JobError(f"job {key(job)} failed: {exc!r}") from exc
                on_result(job, future.result())
        finally:
            # On error or Ctrl-C, do not start queued jobs; finished answers are already stored.
            pool.shutdown(wait=True, cancel_futures=True)


def exit_with_parent(parent: int, poll_s: float = 0.5) -> None:
    """Worker initializer: end this process as soon as ``parent`` is gone (e.g. after ``kill -9``).

    A daemon thread polls the parent id (an orphan is re-parented, so its
    ``getppid()`` changes); the pool's own clean-up never runs when the parent
    is killed, and without this the workers would keep computing.
    """
    if os.getppid() != parent:
        os._exit(1)

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(poll_s)
        os._exit(1)  # no clean-up to do: answers are stored by the parent only

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()


class DaskEngine:
    """The workers of a running Dask cluster, reached through ``dask.distributed.Client``."""

    def __init__(self, client: Any, address: str) -> None:
        self.client = client
        self.description = f"Dask cluster {address}"

    def run(self, fn: Callable[[Any], Any], jobs: Sequence[Any], on_result: OnResult, key: Key) -> None:
        from dask.distributed import as_completed as dask_as_completed

        if not jobs:
            return
        futures = self.client.map(fn, jobs, key=[f"uavjrc-{key(job)}" for job in jobs], pure=False, retries=0)
        job_of = dict(zip((f.key for f in futures), jobs, strict=True))
        try:
            for future in dask_as_completed(futures):
                job = job_of[future.key]
                if future.status == "error":
                    raise JobError(f"job {key(job)} failed on a Dask worker: {future.exception()!r}")
                on_result(job, future.result())
                future.release()
        finally:
            self.client.cancel(futures)  # nothing left running for us on a shared cluster


@contextlib.contextmanager
def open_engine(workers: int | None = None, scheduler: str | None = None) -> Iterator[Engine]:
    """The engine for the options: Dask with ``scheduler``, else a pool of ``workers`` (1: in-process).

    Raises
    ------
    InputError
        If the Dask scheduler cannot be reached (before anything else happens).
    """
    if not scheduler:
        n = workers or default_workers()
        yield SerialEngine() if n == 1 else PoolEngine(n)
        return
    from dask.distributed import Client

    try:
        client = Client(scheduler, timeout=_DASK_CONNECT_TIMEOUT_S)
    except (OSError, TimeoutError, ValueError) as exc:
        raise InputError(f"cannot connect to a Dask scheduler there ({exc})", "--scheduler", scheduler) from None
    try:
        yield DaskEngine(client, scheduler)
    finally:
        client.close()


def run_jobs(
    fn: Callable[[J], Any],
    jobs: Sequence[J],
    on_result: OnResult,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    key: Key = str,
) -> None:
    """Open the engine for ``workers``/``scheduler`` and run ``fn`` over ``jobs`` on it.

    Parameters
    ----------
    fn : callable
        A module-level (picklable) function of one job.
    jobs : sequence
        Picklable jobs, submitted in this order (put long ones first).
    on_result : callable
        ``on_result(job, value)``, called in this process in completion order.
    workers : int, optional
        Local processes (default: all cores); 1 runs in this process. Ignored with ``scheduler``.
    scheduler : str, optional
        Address of a running Dask scheduler (``tcp://host:port``).
    key : callable
        Names a job in error messages and Dask task keys.

    Raises
    ------
    JobError
        When a job raises; answers already passed to ``on_result`` stay valid.
    """
    with open_engine(workers, scheduler) as engine:
        engine.run(fn, jobs, on_result, key)


@contextlib.contextmanager
def _one_thread_per_process() -> Iterator[None]:
    """Set the BLAS/OpenMP thread variables while workers start (they inherit the environment)."""
    saved = {name: os.environ.get(name) for name in _THREAD_VARS}
    os.environ.update({name: "1" for name in _THREAD_VARS})
    try:
        yield
    finally:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value
