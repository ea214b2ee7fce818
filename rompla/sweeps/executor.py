"""Where a sweep's jobs run: in this process, a pool of local processes, or a Ray cluster.

Every executor takes jobs as ``submit(fn, *args) -> concurrent.futures.Future``, so one driver
loop (:func:`run_jobs`) serves them all.  A job's result is the return value of a picklable,
module-level function; on Ray it travels back to the driver, so the cluster needs no disk shared
with it (``shared_disk`` says whether a job may write to the driver's folders itself).
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import traceback
from collections import deque
from collections.abc import Callable, Hashable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any

import numba

__all__ = [
    "Executor",
    "JobError",
    "LocalExecutor",
    "RayExecutor",
    "in_order",
    "make_executor",
    "map_jobs",
    "or_local",
    "run_jobs",
]


class JobError(RuntimeError):
    """A job that raised, or whose worker died, after its retries: its last error's text."""


class Executor:
    """The executor protocol: ``submit``, ``restart`` after a broken worker, ``close``."""

    shared_disk: bool = True
    workers: int = 1

    def submit(self, fn: Callable, *args: Any) -> Future:  # pragma: no cover - protocol
        raise NotImplementedError

    def restart(self) -> None:
        """Replace workers that died (a no-op where the backend does it)."""

    def close(self) -> None:
        """Stop the workers, cancelling jobs not yet started."""

    def terminate(self) -> None:
        """Stop the workers now, ending the jobs they run (the sweep was interrupted)."""
        self.close()


class LocalExecutor(Executor):
    """``workers`` local processes (default: every core); ``workers=1`` runs each job in this
    process when it is submitted (no pool: tracebacks and debuggers work as usual)."""

    def __init__(self, workers: int | None = None) -> None:
        cores = os.cpu_count() or 1
        workers = cores if workers is None else int(workers)
        if workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers}")
        self.workers = workers
        # The workers share the cores: each runs its compiled kernels on its share of them.
        self._threads = max(1, cores // workers)
        self._pool = self._new_pool() if workers > 1 else None

    def _new_pool(self) -> ProcessPoolExecutor:
        # Workers forked from a process that has run numba's parallel kernels on GNU OpenMP
        # (GAL-MPC's population cost) are killed when they run one: fork a clean server instead.
        return ProcessPoolExecutor(
            self.workers, mp_context=multiprocessing.get_context("forkserver")
        )

    def submit(self, fn: Callable, *args: Any) -> Future:
        if self._pool is not None:
            try:
                return self._pool.submit(_with_threads, self._threads, fn, *args)
            except BrokenProcessPool as err:
                # A worker died since the last result came: this job's result says so, as
                # the results of the jobs it took along do (run_jobs then restarts the pool).
                broken: Future = Future()
                broken.set_exception(err)
                return broken
        future: Future = Future()
        try:
            future.set_result(fn(*args))
        except Exception as err:  # handed to the driver like a worker's
            future.set_exception(err)
        return future

    def restart(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._pool = self._new_pool()

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)

    def terminate(self) -> None:
        if self._pool is not None:
            # Shutting the pool down leaves a running job's worker at it until the job ends;
            # the pool names its workers only privately before Python 3.14's terminate_workers.
            workers = list((self._pool._processes or {}).values())
            self._pool.shutdown(wait=False, cancel_futures=True)
            for worker in workers:
                worker.terminate()


class RayExecutor(Executor):
    """Jobs as Ray tasks of one CPU each.

    Args:
        address: ``"local"`` starts a Ray instance on this machine; anything else is the
            address of a running cluster to join (``ray start --head`` prints it).
    """

    shared_disk = False

    def __init__(self, address: str = "local") -> None:
        try:
            import ray
        except ImportError as err:
            raise ValueError(
                "--ray needs Ray: pip install 'rompla[ray]' (or 'ray[default]')"
            ) from err
        self._ray = ray
        if not ray.is_initialized():
            # Ray reports usage statistics by default; rompla does not, unless the user says so.
            os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
            ray.init(
                address=None if address == "local" else address,
                include_dashboard=False,
                log_to_driver=False,
                configure_logging=False,
            )
        self.workers = int(ray.cluster_resources().get("CPU", 1))
        self._task: Any = None

    def submit(self, fn: Callable, *args: Any) -> Future:
        if self._task is None:
            # A task that fails is retried by run_jobs, which also reports it; not by Ray.
            self._task = self._ray.remote(num_cpus=1, max_retries=0)(_with_threads)
        return self._task.remote(1, fn, *args).future()

    def close(self) -> None:
        self._ray.shutdown()


def _with_threads(threads: int, fn: Callable, *args: Any) -> Any:
    """``fn(*args)`` in a worker, with numba's parallel kernels (GAL-MPC's population cost) on
    ``threads`` threads: a worker's default of every core, in every worker, would have the
    processes fight over the cores."""
    numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
    return fn(*args)


def make_executor(*, workers: int | None = None, ray: str | None = None) -> Executor:
    """A :class:`RayExecutor` at ``ray`` (``"local"`` or a cluster address) if given, else a
    :class:`LocalExecutor` of ``workers`` processes (default: every core)."""
    return RayExecutor(ray) if ray else LocalExecutor(workers)


@contextlib.contextmanager
def or_local(executor: Executor | None) -> Iterator[Executor]:
    """``executor`` as it is, or (None) a :class:`LocalExecutor` of every core, closed after."""
    if executor is not None:
        yield executor
        return
    local = LocalExecutor()
    try:
        yield local
    finally:
        local.close()


def in_order(executor: Executor | None, fn: Callable, jobs: Iterable[tuple]) -> Iterator:
    """``fn(*args)`` for each ``args`` of ``jobs``, in order: with ``executor``, up to its
    ``workers`` jobs run at once, the next submitted as a result is taken; None runs each here
    when its result is asked for.  A caller that stops early cancels the jobs not yet started
    (those running end unheeded), so only ``jobs``' order decides what is returned.
    """
    if executor is None:
        for args in jobs:
            yield fn(*args)
        return
    running: deque[Future] = deque()
    try:
        for args in jobs:
            running.append(executor.submit(fn, *args))
            if len(running) >= executor.workers:
                yield running.popleft().result()
        while running:
            yield running.popleft().result()
    finally:
        for job in running:
            job.cancel()


def map_jobs(
    executor: Executor, jobs: Iterable[tuple[Hashable, Callable, tuple]], *, what: str
) -> dict:
    """Every job's result by key, once all have run (no retries).

    Raises:
        RuntimeError: naming ``what`` and each job that failed, with its error.
    """
    done: dict = {}
    run_jobs(executor, jobs, on_done=done.__setitem__, retries=0)
    errors = {str(key): str(r) for key, r in done.items() if isinstance(r, JobError)}
    if errors:
        raise RuntimeError(f"{what}: runs failed: {errors}")
    return done


def run_jobs(
    executor: Executor,
    jobs: Iterable[tuple[Hashable, Callable, tuple]],
    *,
    on_done: Callable[[Hashable, Any], None],
    more: Callable[[Hashable, Any], Iterable[tuple[Hashable, Callable, tuple]]] | None = None,
    retries: int = 1,
) -> None:
    """Run ``(key, fn, args)`` jobs on ``executor``, calling ``on_done(key, result)`` in this
    process as each finishes; ``result`` is a :class:`JobError` for a job that still failed after
    ``retries`` more attempts (a raise, or its worker's death).  ``more(key, result)`` may add
    jobs as results come.  A failed job is never fatal to the others.

    Only as many jobs as the executor has workers are in flight: each result is handed over as
    soon as it comes, also by an executor that runs a job when it is submitted."""
    attempts: dict[Hashable, int] = {}
    pending: dict[Future, tuple[Hashable, Callable, tuple]] = {}
    queue = deque(jobs)

    def submit(job: tuple[Hashable, Callable, tuple]) -> None:
        attempts[job[0]] = attempts.get(job[0], 0) + 1
        pending[executor.submit(job[1], *job[2])] = job

    def fill() -> None:
        while queue and len(pending) < max(1, executor.workers):
            submit(queue.popleft())

    def finish(job: tuple[Hashable, Callable, tuple], result: Any) -> None:
        on_done(job[0], result)
        queue.extendleft(reversed(list(more(job[0], result) if more is not None else ())))

    def isolated(job: tuple[Hashable, Callable, tuple]) -> Any:
        """Run ``job`` alone, so that a worker's death is its own, with its retries."""
        for _ in range(retries + 1):
            result = _outcome(executor.submit(job[1], *job[2]))
            if result is _BROKEN:
                executor.restart()
                result = JobError("its worker process died")
            if not isinstance(result, JobError):
                break
        return result

    fill()
    while pending:
        finished, _ = wait(pending, return_when=FIRST_COMPLETED)
        lost = []
        for future in finished:
            job = pending.pop(future)
            result = _outcome(future)
            if result is _BROKEN:
                lost.append(job)
            elif isinstance(result, JobError) and attempts[job[0]] <= retries:
                submit(job)
            else:
                finish(job, result)
        if lost:
            # A dead worker takes its pool and every job in it along, and which job killed it
            # is unknown: a new pool, and each of those jobs alone.
            lost += pending.values()
            pending.clear()
            executor.restart()
            for job in lost:
                finish(job, isolated(job))
        fill()


_BROKEN = object()


def _outcome(future: Future) -> Any:
    """The job's result, a :class:`JobError` with its exception's text, or ``_BROKEN``."""
    try:
        return future.result()
    except BrokenProcessPool:
        return _BROKEN
    except Exception as err:  # reported, never fatal to the sweep
        return JobError("".join(traceback.format_exception_only(type(err), err)).strip())
