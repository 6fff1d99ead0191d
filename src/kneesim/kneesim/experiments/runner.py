"""Run independent experiment tasks in this process, in local worker processes or on Ray.

A task is a module-level function and a picklable spec; :func:`run_task` calls it
and turns an exception into a result with an ``error`` field, so one failed trial
never ends an experiment. Every backend returns the results in the order of the
tasks, whatever order they finish in, so that an experiment's output does not
depend on the number of workers::

    backend = make_backend(workers=2)            # or make_backend(ray="local")
    results = backend.map([(fn, spec), ...], desc="trials")
    backend.close()

Ray is an optional import (the ``ray`` extra): ``ray="local"`` starts a local
instance for the run and stops it at :meth:`RayBackend.close`; any other value
is the address of a running cluster (``ray.init(address=...)``), whose workers
must have this project installed.

Same numbers everywhere: every task runs in a fresh process with one BLAS
thread (:data:`TASK_ENV`), also with one worker. OpenBLAS sums in a different
order with another thread count, and that last-bit difference in an offline
policy's Q matrix changes the actions and so the whole trial (measured: the
same data trained in a Ray worker, which Ray gives ``OMP_NUM_THREADS=1``, and
in a process with the default two threads gave different trials). Results are
still only identical on the same kind of CPU (OpenBLAS picks its kernels per CPU).
"""

from __future__ import annotations

import logging
import os
import sys
import time
import traceback
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from multiprocessing import get_context
from typing import Any, Protocol

import numpy as np
from tqdm import tqdm

Task = tuple[Callable[[dict[str, Any]], dict[str, Any]], dict[str, Any]]

# Environment of every task process: read by the BLAS libraries when numpy loads.
TASK_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def trial_seed(experiment_seed: int, index: int) -> int:
    """Seed of trial ``index`` of an experiment: a 31-bit integer from ``SeedSequence``.

    Depends only on (experiment seed, trial index), not on which worker runs the trial.
    """
    return int(np.random.SeedSequence([experiment_seed, index]).generate_state(1)[0] >> 1)


def run_task(fn: Callable[[dict[str, Any]], dict[str, Any]], spec: dict[str, Any]) -> dict[str, Any]:
    """``fn(spec)`` with its wall time; an exception becomes ``{"error": ...}``, never a raise.

    Returns
    -------
    dict
        ``fn``'s result plus ``wall_s`` [s]; on an exception ``error`` (type and
        message) and ``traceback`` instead of the result.
    """
    # Safety resets log a warning each; in a batch of trials they drown the progress bar.
    logging.getLogger("pice_tuner").setLevel(logging.ERROR)
    t0 = time.perf_counter()
    try:
        result = dict(fn(spec))
    except Exception as error:  # noqa: BLE001 - any trial failure is data, not a crash
        result = {"error": f"{type(error).__name__}: {error}", "traceback": traceback.format_exc()}
    result["wall_s"] = time.perf_counter() - t0
    return result


class Backend(Protocol):
    """Runs tasks and returns their results in task order."""

    def map(self, tasks: Sequence[Task], desc: str = "tasks") -> list[dict[str, Any]]: ...

    def close(self) -> None: ...


def _bar(total: int, desc: str) -> tqdm:
    return tqdm(total=total, desc=desc, unit="task", disable=not sys.stderr.isatty() or total == 0)


class LocalBackend:
    """Tasks in a pool of ``workers`` spawned processes (one process for ``workers == 1`` too).

    Spawned (not forked) workers: each loads numpy with :data:`TASK_ENV` and
    builds its own pybullet client and osqp solvers, with no state copied from
    the parent. The variables are set in this process's environment (which its
    own, already loaded BLAS ignores) so that the spawned workers inherit them.
    """

    def __init__(self, workers: int = 1) -> None:
        if workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers}")
        self.workers = workers
        self._pool: ProcessPoolExecutor | None = None

    def map(self, tasks: Sequence[Task], desc: str = "tasks") -> list[dict[str, Any]]:
        results: list[dict[str, Any] | None] = [None] * len(tasks)
        if self._pool is None and tasks:
            os.environ.update(TASK_ENV)
            self._pool = ProcessPoolExecutor(self.workers, mp_context=get_context("spawn"))
        with _bar(len(tasks), desc) as bar:
            futures = {self._pool.submit(run_task, fn, spec): i for i, (fn, spec) in enumerate(tasks)}
            for future in as_completed(futures):
                results[futures[future]] = _result_or_error(future.result)
                bar.update()
        return results  # type: ignore[return-value]

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None


def _result_or_error(get: Callable[[], dict[str, Any]]) -> dict[str, Any]:
    """A worker that died (killed, out of memory) is a failed task too."""
    try:
        return get()
    except Exception as error:  # noqa: BLE001
        return {"error": f"worker failed: {type(error).__name__}: {error}", "wall_s": float("nan")}


class RayBackend:
    """The same tasks as Ray remote tasks, one CPU each.

    Parameters
    ----------
    address : str
        ``"local"`` starts a local Ray instance (stopped by :meth:`close`);
        otherwise the address of a running cluster, e.g. ``"ray://head:10001"`` or ``"auto"``.
    num_cpus : int, optional
        CPUs of the local instance (default: Ray's, all cores).
    """

    def __init__(self, address: str, num_cpus: int | None = None) -> None:
        try:  # deferred on purpose: ray is the optional ray extra, needed only with --ray
            import ray
        except ModuleNotFoundError as error:
            raise RuntimeError("--ray needs the ray extra: pip install -e '.[ray]'") from error
        self._ray = ray
        self._started = not ray.is_initialized()
        if self._started:
            runtime_env = {"env_vars": TASK_ENV}
            if address == "local":
                ray.init(num_cpus=num_cpus, include_dashboard=False, log_to_driver=False,
                         runtime_env=runtime_env)
            else:
                ray.init(address=address, log_to_driver=False, runtime_env=runtime_env)
        self._remote = ray.remote(num_cpus=1)(run_task)

    def map(self, tasks: Sequence[Task], desc: str = "tasks") -> list[dict[str, Any]]:
        ray = self._ray
        refs = [self._remote.remote(fn, spec) for fn, spec in tasks]
        index = {ref: i for i, ref in enumerate(refs)}
        results: list[dict[str, Any] | None] = [None] * len(tasks)
        pending = list(refs)
        with _bar(len(tasks), desc) as bar:
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                for ref in done:
                    results[index[ref]] = _result_or_error(lambda ref=ref: ray.get(ref))
                    bar.update()
        return results  # type: ignore[return-value]

    def close(self) -> None:
        if self._started and self._ray.is_initialized():
            self._ray.shutdown()


def make_backend(workers: int = 1, ray: str | None = None) -> Backend:
    """Ray if ``ray`` is given (an address or ``"local"``), else local processes."""
    if ray:
        return RayBackend(ray, num_cpus=workers if ray == "local" and workers > 1 else None)
    return LocalBackend(workers)
