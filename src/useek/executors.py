"""Independent jobs on this machine's processes or on a Ray cluster, with the same results.

A :class:`Job` is a module-level function, its arguments and an identity (``key``). An
:class:`Executor` runs jobs in any order and hands back one :class:`JobOutcome` per job, by key;
nothing about the result depends on which worker ran a job or when, so a seeded job gives the
same value on either backend. Two backends:

- :class:`LocalExecutor` (the default, no extra dependency): ``workers`` processes of this
  machine (1: in this process);
- :class:`RayExecutor` (``pip install useek[ray]``): tasks on a Ray cluster at ``address``, or on
  a local Ray started for the run.

Faults: a job whose worker process dies is run again (at most ``max_retries`` more times; the
outcome records its attempts). A job that still kills its worker is given up with an ``error``
outcome, and the other jobs complete. A job whose function raises is not retried: it is a
result (its error message), not a fault of the worker.
"""

from __future__ import annotations

import os
import time
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from typing import Any

#: The backends :func:`make_executor` knows.
EXECUTORS = ("local", "ray")


@dataclass(frozen=True)
class Job:
    """One independent job: ``function(*args)`` with ``threads`` threads, known by ``key``."""

    key: str
    function: Callable[..., Any]
    args: tuple = ()
    threads: int = 1

    def __post_init__(self) -> None:
        if not isinstance(self.threads, int) or self.threads < 1:
            raise ValueError(f"job {self.key}: threads must be a positive integer, got {self.threads!r}")


@dataclass
class JobOutcome:
    """What a job gave: its ``value``, or the ``error`` that ended it; ``attempts`` > 1 when its
    worker died and it was run again."""

    key: str
    value: Any = None
    error: str | None = None
    attempts: int = 1

    @property
    def ok(self) -> bool:
        return self.error is None


def _set_threads(threads: int) -> None:
    os.environ["OMP_NUM_THREADS"] = str(threads)
    try:
        import torch

        torch.set_num_threads(threads)
    except ImportError:  # pragma: no cover - torch is a dependency
        pass


def run_job(function: Callable[..., Any], args: tuple, threads: int) -> Any:
    """``function(*args)`` with ``threads`` threads (in whatever process runs it)."""
    _set_threads(threads)
    return function(*args)


class Executor(ABC):
    """Runs independent jobs; see the module docstring."""

    name: str = ""

    def __init__(self, workers: int = 1, max_retries: int = 2) -> None:
        if not isinstance(workers, int) or workers < 1:
            raise ValueError(f"workers must be a positive integer, got {workers!r}")
        if not isinstance(max_retries, int) or max_retries < 0:
            raise ValueError(f"max_retries must be an integer >= 0, got {max_retries!r}")
        self.workers = workers
        self.max_retries = max_retries
        #: Seconds the backend took to start (0 for the local pool).
        self.startup_s = 0.0

    @abstractmethod
    def run(self, jobs: Sequence[Job], on_done: Callable[[JobOutcome], None]) -> None:
        """Run ``jobs``; call ``on_done`` once per job, in this process, as each finishes.

        Raises:
            ValueError: two jobs with the same key.
        """

    def map(self, jobs: Sequence[Job]) -> dict[str, JobOutcome]:
        """Every job's outcome, by key."""
        out: dict[str, JobOutcome] = {}
        self.run(jobs, lambda o: out.__setitem__(o.key, o))
        return out

    def close(self) -> None:
        """Release what the backend holds (a Ray started for the run is shut down)."""

    def __enter__(self) -> "Executor":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _check_keys(jobs: Sequence[Job]) -> None:
    seen: set[str] = set()
    for job in jobs:
        if job.key in seen:
            raise ValueError(f"two jobs share the key {job.key!r}: results are gathered by key")
        seen.add(job.key)


def _died(attempts: int) -> str:
    return f"the job killed its worker process ({attempts} attempt{'s' if attempts > 1 else ''})"


class LocalExecutor(Executor):
    """``workers`` processes of this machine (1: every job in this process, in order)."""

    name = "local"

    def run(self, jobs: Sequence[Job], on_done: Callable[[JobOutcome], None]) -> None:
        _check_keys(jobs)
        if self.workers == 1:
            for job in jobs:
                on_done(self._here(job))
            return
        done: set[str] = set()
        try:
            with ProcessPoolExecutor(self.workers) as pool:
                futures = {pool.submit(run_job, j.function, j.args, j.threads): j for j in jobs}
                pending = set(futures)
                while pending:
                    finished, pending = wait(pending, return_when=FIRST_COMPLETED)
                    for fut in finished:
                        job = futures[fut]
                        exc = fut.exception()
                        if isinstance(exc, BrokenProcessPool):
                            raise exc
                        done.add(job.key)
                        on_done(JobOutcome(job.key, None if exc else fut.result(), None if exc is None else f"{type(exc).__name__}: {exc}"))
        except BrokenProcessPool:
            # a worker died: the pool cannot say which job killed it, so every unfinished job
            # runs again in a process of its own, which identifies the one at fault
            for job in [j for j in jobs if j.key not in done]:
                on_done(self._isolated(job))

    def _here(self, job: Job) -> JobOutcome:
        try:
            return JobOutcome(job.key, job.function(*job.args))
        except Exception as exc:  # noqa: BLE001 - a job's error is its outcome
            return JobOutcome(job.key, error=f"{type(exc).__name__}: {exc}")

    def _isolated(self, job: Job) -> JobOutcome:
        for attempt in range(2, self.max_retries + 2):
            try:
                with ProcessPoolExecutor(1) as pool:
                    fut = pool.submit(run_job, job.function, job.args, job.threads)
                    try:
                        return JobOutcome(job.key, fut.result(), attempts=attempt)
                    except BrokenProcessPool:
                        raise
                    except Exception as exc:  # noqa: BLE001
                        return JobOutcome(job.key, error=f"{type(exc).__name__}: {exc}", attempts=attempt)
            except BrokenProcessPool:
                continue
        return JobOutcome(job.key, error=_died(self.max_retries + 1), attempts=self.max_retries + 1)


class RayExecutor(Executor):
    """Ray tasks: on the cluster at ``address`` (``"auto"``: the one this machine belongs to), or
    on a local Ray with ``workers`` CPUs started for the run and shut down by :meth:`close`.
    Each job asks Ray for ``threads`` CPUs."""

    name = "ray"

    def __init__(self, workers: int = 2, max_retries: int = 2, address: str | None = None) -> None:
        super().__init__(workers, max_retries)
        try:
            import ray
        except ImportError:
            raise ValueError("the ray executor needs Ray: pip install 'useek[ray]'") from None
        self._ray = ray
        self._started_here = not ray.is_initialized()
        start = time.perf_counter()
        if self._started_here:
            options: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False, "configure_logging": False}
            if address:
                ray.init(address=address, **options)
            else:
                ray.init(num_cpus=workers, **options)
        self.startup_s = time.perf_counter() - start
        self._remote = ray.remote(max_retries=0)(run_job)

    def run(self, jobs: Sequence[Job], on_done: Callable[[JobOutcome], None]) -> None:
        _check_keys(jobs)
        ray = self._ray
        attempts = {j.key: 1 for j in jobs}
        by_ref: dict[Any, Job] = {}

        def submit(job: Job) -> None:
            by_ref[self._remote.options(num_cpus=job.threads).remote(job.function, job.args, job.threads)] = job

        for job in jobs:
            submit(job)
        while by_ref:
            ready, _ = ray.wait(list(by_ref), num_returns=1)
            for ref in ready:
                job = by_ref.pop(ref)
                try:
                    value = ray.get(ref)
                except (ray.exceptions.WorkerCrashedError, ray.exceptions.NodeDiedError, ray.exceptions.LocalRayletDiedError):
                    if attempts[job.key] <= self.max_retries:
                        attempts[job.key] += 1
                        submit(job)
                    else:
                        on_done(JobOutcome(job.key, error=_died(attempts[job.key]), attempts=attempts[job.key]))
                    continue
                except ray.exceptions.RayTaskError as exc:
                    cause = exc.cause if getattr(exc, "cause", None) is not None else exc
                    on_done(JobOutcome(job.key, error=f"{type(cause).__name__}: {cause}", attempts=attempts[job.key]))
                    continue
                on_done(JobOutcome(job.key, value, attempts=attempts[job.key]))

    def close(self) -> None:
        if self._started_here and self._ray.is_initialized():
            self._ray.shutdown()


def values(jobs: Sequence[Job], executor: Executor | None, what: str = "jobs") -> dict[str, Any]:
    """Every job's value, by key: on ``executor``, or with None in this process, one after
    another, the jobs' own errors propagating as they are.

    Raises:
        RuntimeError: a job failed on the executor (the message names each, with its error).
    """
    if executor is None:
        return {job.key: job.function(*job.args) for job in jobs}
    done = executor.map(jobs)
    failed = [f"{job.key}: {done[job.key].error}" for job in jobs if not done[job.key].ok]
    if failed:
        raise RuntimeError(f"{what} failed: " + "; ".join(failed))
    return {job.key: done[job.key].value for job in jobs}


def make_executor(kind: str = "local", workers: int = 1, address: str | None = None, max_retries: int = 2) -> Executor:
    """The executor named ``kind`` (:data:`EXECUTORS`).

    Raises:
        ValueError: an unknown kind, an address given to the local pool, or Ray not installed.
    """
    if kind == "local":
        if address:
            raise ValueError("--ray-address is for the ray executor (add --executor ray)")
        return LocalExecutor(workers, max_retries)
    if kind == "ray":
        return RayExecutor(workers, max_retries, address)
    raise ValueError(f"unknown executor {kind!r}: choose one of {', '.join(EXECUTORS)}")


__all__ = ["EXECUTORS", "Executor", "Job", "JobOutcome", "LocalExecutor", "RayExecutor", "make_executor", "run_job", "values"]
