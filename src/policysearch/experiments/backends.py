"""Where rollouts run: ``local`` (in-process, batched), ``processes`` (a local pool), ``ray``.

Every backend offers the design's ``evaluate(task, thetas, seeds) -> returns (N,)`` and a
``map(fn, items)`` for whole units of work (the runner's job segments, function-table cells).
Row ``i`` of a batch depends only on ``thetas[i]`` and ``seeds[i]`` (``evaluate_seeded``), so
however a backend splits a batch, the numbers are the same bit for bit.

Remote backends split a batch into chunks that each carry at least ``chunk_seconds`` of work
(a chunk's cost, fixed + per sample, is fitted on the previous chunks of the same task), retry a chunk whose
worker died (``max_retries``), and raise ``EvaluationError`` naming the task and the samples
when a chunk keeps failing or the task raises.
"""

from __future__ import annotations

import os
import socket
import time
import warnings
from collections.abc import Callable, Sequence
from typing import Protocol

import numpy as np

from policysearch.errors import PolicySearchError, TaskWarning

BACKENDS = ("local", "processes", "ray")


class EvaluationError(PolicySearchError):
    """A task failed on some samples, or a worker kept dying while evaluating them."""


class Backend(Protocol):
    workers: int

    def evaluate(self, task, thetas: np.ndarray, seeds: np.ndarray) -> np.ndarray: ...

    def map(self, fn: Callable, items: Sequence) -> list: ...

    def close(self) -> None: ...


# ---- work done in a worker ----------------------------------------------------------------------
_BLAS_PINNED = False


def pin_blas_threads() -> None:
    """One BLAS thread per worker: W workers x C BLAS threads on C cores made eigh ~100x slower."""
    global _BLAS_PINNED
    if not _BLAS_PINNED:
        from threadpoolctl import threadpool_limits

        threadpool_limits(1)
        _BLAS_PINNED = True


def evaluate_chunk(task, thetas: np.ndarray, seeds: np.ndarray) -> tuple[np.ndarray, float, list]:
    """``(returns (n,), seconds, task warnings)`` of one chunk; what a remote call runs. The
    task's ``TaskWarning``s travel back to be re-issued (and counted) where the run is."""
    from policysearch.tasks.base import evaluate_seeded  # here, not at the top: the CLI imports this module

    pin_blas_threads()
    start = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", TaskWarning)
        returns = evaluate_seeded(task, thetas, seeds)
    seconds = time.perf_counter() - start
    for w in caught:
        if not isinstance(w.message, TaskWarning):
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    return returns, seconds, [w.message for w in caught if isinstance(w.message, TaskWarning)]


def call_in_worker(fn: Callable, item):
    pin_blas_threads()
    return fn(item)


# ---- chunking -----------------------------------------------------------------------------------
def plan_chunks(n: int, cost: tuple[float, float] | None, workers: int, chunk_seconds: float) -> list[tuple[int, int]]:
    """``[(start, stop), ...]`` covering ``range(n)``, each chunk worth at least ``chunk_seconds``.

    ``cost = (fixed, per_sample)``: a chunk of m samples takes ``fixed + per_sample * m``
    seconds (``fixed`` is large for a vectorised simulator whose time is per-step overhead).
    None (first batch of a task): one chunk per worker. Otherwise a multiple of ``workers``
    chunks, as many as keep each chunk >= ``chunk_seconds`` and the repeated fixed cost within
    10% of the batch's work; a batch worth less than ``workers`` chunks gets fewer.
    """
    if n <= 0:
        return []
    if cost is None:
        count = workers
    else:
        fixed, per_sample = max(cost[0], 0.0), max(cost[1], 0.0)
        work = per_sample * n
        limits = [float(n)]
        if chunk_seconds > fixed:
            limits.append(work / (chunk_seconds - fixed))  # chunk >= chunk_seconds
        if fixed > 0:
            limits.append(0.1 * (work + workers * fixed) / fixed)  # fixed costs <= 10% of the work
        most = min(limits)
        count = workers * int(most // workers) if most >= workers else int(most)
        count = max(1, count)
    count = min(count, n)
    edges = np.linspace(0, n, count + 1).round().astype(int)
    return [(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:]) if b > a]


def fit_cost(sizes, seconds) -> tuple[float, float]:
    """``(fixed, per_sample) >= 0`` by least squares on chunk timings; per sample only if one size."""
    m, t = np.asarray(sizes, dtype=float), np.asarray(seconds, dtype=float)
    if np.ptp(m) > 0:
        per_sample, fixed = np.polyfit(m, t, 1)
        if fixed >= 0 and per_sample >= 0:
            return float(fixed), float(per_sample)
    return 0.0, float(t.sum() / m.sum())


class LocalBackend:
    """In-process and batched: one ``evaluate_seeded`` call per batch."""

    name = "local"
    workers = 1

    def evaluate(self, task, thetas, seeds):
        from policysearch.tasks.base import evaluate_seeded

        return evaluate_seeded(task, thetas, seeds)

    def map(self, fn, items):
        return [fn(item) for item in items]

    def close(self) -> None:
        pass

    def __repr__(self) -> str:
        return "LocalBackend()"


class _RemoteBackend:
    """Chunking, cost estimates and error messages shared by the process and Ray backends."""

    name = "remote"

    def __init__(self, workers: int | None, chunk_seconds: float, max_retries: int, cost_model=None) -> None:
        if workers is not None and (not isinstance(workers, int) or workers < 1):
            raise ValueError(f"workers must be a positive integer, got {workers!r}")
        if not chunk_seconds > 0:
            raise ValueError(f"chunk_seconds must be positive, got {chunk_seconds!r}")
        if not isinstance(max_retries, int) or max_retries < 0:
            raise ValueError(f"max_retries must be an integer >= 0, got {max_retries!r}")
        self.workers = workers or os.cpu_count() or 1
        self.chunk_seconds, self.max_retries = float(chunk_seconds), max_retries
        self._timings: dict[int, list] = {}  # id(task) -> recent (chunk size, seconds)
        self._tasks: dict[int, object] = {}  # keeps the tasks alive so their ids stay unique
        self.cost_model = cost_model  # task -> (fixed, per_sample) seconds instead of measured ones

    def evaluate(self, task, thetas, seeds):
        from policysearch.tasks.base import check_batch

        thetas, seeds = check_batch(thetas, seeds)
        self._tasks[id(task)] = task
        n = thetas.shape[0]
        chunks = plan_chunks(n, self.cost(task), self.workers, self.chunk_seconds)

        def failure(i: int, why: str) -> EvaluationError:
            a, b = chunks[i]
            return EvaluationError(f"evaluating {task!r} failed on samples {a}-{b - 1} of a batch of {n}: {why}")

        results = self._run_chunks(task, [(thetas[a:b], seeds[a:b]) for a, b in chunks], failure)
        timings = self._timings.setdefault(id(task), [])
        timings.extend((b - a, r[1]) for (a, b), r in zip(chunks, results))
        del timings[:-64]  # the task's recent behaviour
        for result in results:
            for warning in result[2]:
                warnings.warn(warning, stacklevel=2)
        return np.concatenate([r[0] for r in results]) if results else np.zeros(0)

    def cost(self, task) -> tuple[float, float] | None:
        """``(fixed, per_sample)`` seconds of a chunk of this task: from ``cost_model`` when one
        was given (deterministic chunking, for tests), else fitted on the task's recent chunks."""
        if self.cost_model is not None:
            return self.cost_model(task)
        timings = self._timings.get(id(task))
        return fit_cost(*zip(*timings)) if timings else None

    def map(self, fn, items):
        def failure(i: int, why: str) -> EvaluationError:
            return EvaluationError(f"work item {i} of {len(items)} failed: {why}")

        return self._run_items(fn, items, failure)


# ---- processes ----------------------------------------------------------------------------------
class ProcessBackend(_RemoteBackend):
    """A pool of ``workers`` local processes (spawned, one BLAS thread each).

    A chunk whose worker died (killed, out of memory) is resubmitted to a fresh pool up to
    ``max_retries`` times; an exception raised by the task is not retried.
    """

    name = "processes"

    def __init__(self, workers: int | None = None, chunk_seconds: float = 0.1, max_retries: int = 3,
                 cost_model=None) -> None:
        super().__init__(workers, chunk_seconds, max_retries, cost_model)
        self._pool = None

    def _executor(self):
        if self._pool is None:
            import multiprocessing
            from concurrent.futures import ProcessPoolExecutor

            self._pool = ProcessPoolExecutor(self.workers, mp_context=multiprocessing.get_context("spawn"))
        return self._pool

    def _submit_all(self, fn, args_list, failure):
        """Run ``fn(*args)`` for each, retrying the ones whose worker died; ordered results."""
        from concurrent.futures.process import BrokenProcessPool

        results: list = [None] * len(args_list)
        pending = list(range(len(args_list)))
        attempts = 0
        while pending:
            pool = self._executor()
            futures = {i: pool.submit(fn, *args_list[i]) for i in pending}
            broken = []
            for i, future in futures.items():
                try:
                    results[i] = future.result()
                except BrokenProcessPool:
                    broken.append(i)
                except Exception as exc:  # the task itself raised: deterministic, not retried
                    self.close()
                    raise failure(i, f"{type(exc).__name__}: {exc}") from None
            pending = broken
            if pending:
                self.close()  # a broken pool cannot be reused
                attempts += 1
                if attempts > self.max_retries:
                    raise failure(pending[0], f"a worker process died {attempts} times (killed, out of memory, or "
                                               "failed to start: a script that starts a run must guard it with "
                                               "if __name__ == '__main__':)")
        return results

    def _run_chunks(self, task, pieces, failure):
        return self._submit_all(evaluate_chunk, [(task, t, s) for t, s in pieces], failure)

    def _run_items(self, fn, items, failure):
        return self._submit_all(call_in_worker, [(fn, item) for item in items], failure)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def __repr__(self) -> str:
        return f"ProcessBackend(workers={self.workers}, chunk_seconds={self.chunk_seconds})"


# ---- ray ----------------------------------------------------------------------------------------
def _import_ray():
    try:
        import ray
    except ImportError:
        raise PolicySearchError("the ray backend needs Ray, an optional extra: pip install 'policysearch[ray]'") from None
    return ray


def check_reachable(address: str, timeout: float = 3.0) -> None:
    """Fail fast, with what to do, when ``host:port`` accepts no connection."""
    if address == "auto":
        return
    host, sep, port = address.removeprefix("ray://").rpartition(":")
    if not sep or not port.isdigit():
        raise PolicySearchError(f"--ray-address must be HOST:PORT (e.g. 127.0.0.1:6379) or 'auto', got {address!r}")
    try:
        socket.create_connection((host, int(port)), timeout=timeout).close()
    except OSError as exc:
        raise PolicySearchError(
            f"cannot reach a Ray cluster at {address} ({exc.strerror or exc}); start one with "
            "'ray start --head' and pass the address it prints, or leave out --ray-address for a local cluster"
        ) from None


class RayBackend(_RemoteBackend):
    """Ray tasks on an existing cluster (``address``) or on a local one started here.

    Ray resubmits a task whose worker died, up to ``max_retries`` times; the task's own
    exceptions are not retried. A local cluster started here is shut down by ``close``.
    """

    name = "ray"

    def __init__(self, workers: int | None = None, address: str | None = None, chunk_seconds: float = 0.1,
                 max_retries: int = 3, cost_model=None) -> None:
        super().__init__(workers, chunk_seconds, max_retries, cost_model)
        ray = _import_ray()
        self._ray = ray
        self._owns_cluster = False
        if address:
            check_reachable(address)
        if not ray.is_initialized():
            if address:
                ray.init(address=address, logging_level="ERROR", log_to_driver=False)
            else:
                ray.init(num_cpus=self.workers, include_dashboard=False, logging_level="ERROR", log_to_driver=False)
                self._owns_cluster = True
        if workers is None:
            self.workers = max(1, int(ray.cluster_resources().get("CPU", 1)))
        options = {"max_retries": max_retries, "retry_exceptions": False}
        self._evaluate_remote = ray.remote(evaluate_chunk).options(**options)
        self._call_remote = ray.remote(call_in_worker).options(**options)
        self._refs: dict[int, object] = {}  # id(task) -> object-store reference, shipped once

    def _gather(self, refs, failure):
        ray = self._ray
        results = []
        for i, ref in enumerate(refs):
            try:
                results.append(ray.get(ref))
            except ray.exceptions.RayTaskError as exc:
                cause = exc.cause if getattr(exc, "cause", None) is not None else exc
                raise failure(i, f"{type(cause).__name__}: {cause}") from None
            except (ray.exceptions.WorkerCrashedError, ray.exceptions.NodeDiedError, ray.exceptions.RayError) as exc:
                raise failure(i, f"the worker died {self.max_retries + 1} times ({type(exc).__name__})") from None
        return results

    def _run_chunks(self, task, pieces, failure):
        ref = self._refs.get(id(task))
        if ref is None:
            ref = self._refs[id(task)] = self._ray.put(task)
        return self._gather([self._evaluate_remote.remote(ref, t, s) for t, s in pieces], failure)

    def _run_items(self, fn, items, failure):
        return self._gather([self._call_remote.remote(fn, item) for item in items], failure)

    def close(self) -> None:
        if self._owns_cluster and self._ray.is_initialized():
            self._ray.shutdown()
        self._owns_cluster = False
        self._refs.clear()

    def __repr__(self) -> str:
        return f"RayBackend(workers={self.workers}, chunk_seconds={self.chunk_seconds})"


def make_backend(name: str = "local", workers: int | None = None, ray_address: str | None = None,
                 chunk_seconds: float = 0.1, max_retries: int = 3):
    """A backend by name (``local``, ``processes``, ``ray``)."""
    if name not in BACKENDS:
        raise ValueError(f"unknown backend {name!r}; available: {', '.join(BACKENDS)}")
    if ray_address and name != "ray":
        raise ValueError("--ray-address needs --backend ray")
    if name == "local":
        return LocalBackend()
    if name == "processes":
        return ProcessBackend(workers, chunk_seconds, max_retries)
    return RayBackend(workers, ray_address, chunk_seconds, max_retries)
