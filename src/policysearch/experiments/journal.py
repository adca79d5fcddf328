"""The checkpoint journal of a run directory: metrics.csv appended per round, then
``checkpoints/state.json`` (every job's optimizer and RNG state, and the metrics.csv length it
covers) rewritten atomically; read back for ``resume`` and ``load_run``.

Every job is journaled the same way, the function table's included (``jobs.run_settings``: the
settings after the config's); only the config's settings have rows in metrics.csv. A table job's
result (``function_table.job_evaluations``) is its state: rollouts used and ``reached_at``.

A kill at any point leaves either the previous state (whose ``metrics_bytes`` cuts off any row
written after it) or the new one; ``state.json`` is never half-written (``atomic_write``).

Large arrays (a learner's reused transitions) go to ``checkpoints/arrays/<sha256>.npy``, named by
their content and written before the ``state.json`` that refers to them: an array that stays the
same from round to round is written once, and files no state refers to are removed after a commit.
Float arrays of middling size (a covariance, the stopping rules' f histories) are stored in
``state.json`` as base64 of their little-endian bytes, ``{"__float64__": ..., "shape": [...]}``:
exact, and 5-7x cheaper to write than their decimal text (a PGPE job at d = 30: 1.6 ms to 0.33 ms
a commit; the optimizers preset journals ~1,000 such jobs every round).
"""

from __future__ import annotations

import base64
import csv
import hashlib
import io
import json
import os
from pathlib import Path

import numpy as np

from policysearch.errors import PolicySearchError
from policysearch.experiments.config import ExperimentConfig
from policysearch.experiments.function_table import legacy_cells
from policysearch.experiments.jobs import Job, new_job, run_settings, task_for
from policysearch.experiments.registry import restore_optimizer
from policysearch.experiments.rundir import atomic_write

METRIC_COLUMNS = ("setting", "repetition", "iteration", "episodes", "mean_return", "max_return", "mean_std")
STATE_FILE = "state.json"
STATE_VERSION = 1
ARRAY_DIR = "arrays"
LARGE_ARRAY = 1024  # elements: from this size an array is stored as a .npy file beside state.json
BINARY_ARRAY = 32  # elements: from this size a float array is stored as base64 in state.json


def _jsonable(obj):
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"cannot store {type(obj).__name__} in a checkpoint")


class _ArrayStore:
    """``default=`` for json.dumps that moves large arrays to content-named .npy files."""

    def __init__(self, directory: Path) -> None:
        self.directory, self.referenced = directory, set()

    def __call__(self, obj):
        if isinstance(obj, np.ndarray) and obj.size >= LARGE_ARRAY:
            buffer = io.BytesIO()
            np.save(buffer, np.ascontiguousarray(obj), allow_pickle=False)
            data = buffer.getvalue()
            name = hashlib.sha256(data).hexdigest()
            path = self.directory / f"{name}.npy"
            if not path.exists():
                self.directory.mkdir(parents=True, exist_ok=True)
                atomic_write(path, data)
            self.referenced.add(name)
            return {"__array__": name}
        if isinstance(obj, np.ndarray) and obj.dtype == np.float64 and obj.size >= BINARY_ARRAY:
            data = np.ascontiguousarray(obj, dtype="<f8").tobytes()
            return {"__float64__": base64.b64encode(data).decode("ascii"), "shape": list(obj.shape)}
        return _jsonable(obj)


def job_state(job: Job, settings) -> dict:
    return {"setting": settings[job.setting_index].key, "repetition": job.repetition, "iteration": job.iteration,
            "episodes": job.episodes, "diverged_at": job.diverged_at, "reached_at": job.reached_at, "done": job.done,
            "optimizer": job.optimizer.state_dict(), "rng": job.rng.bit_generator.state,
            "best_return": job.best_return, "best_theta": job.best_theta}


class Journal:
    """metrics.csv appended per round (rows of the first ``recorded`` settings: the config's), then
    ``checkpoints/state.json`` naming the bytes it covers."""

    def __init__(self, run_dir: Path, settings, recorded: int) -> None:
        self.run_dir, self.settings, self.recorded = run_dir, settings, recorded
        self.metrics = open(run_dir / "metrics.csv", "a", newline="")
        self.writer = csv.writer(self.metrics)
        self._fragments: dict[tuple[int, int], tuple[tuple, str, set]] = {}
        self.array_dir = run_dir / "checkpoints" / ARRAY_DIR

    def commit(self, jobs: list[Job], rows: list, finished: bool = False) -> None:
        for index, rep, it, *values in rows:
            if index < self.recorded:
                self.writer.writerow((self.settings[index].key, rep, it, *values))
        self.metrics.flush()
        os.fsync(self.metrics.fileno())
        parts = []
        for job in jobs:
            key, mark = (job.setting_index, job.repetition), (job.iteration, job.done, job.diverged_at)
            cached = self._fragments.get(key)
            if cached is None or cached[0] != mark:  # a job that did not move keeps its text
                store = _ArrayStore(self.array_dir)
                cached = (mark, json.dumps(job_state(job, self.settings), default=store), store.referenced)
                self._fragments[key] = cached
            parts.append(cached[1])
        head = json.dumps({"version": STATE_VERSION, "metrics_bytes": self.metrics.tell(), "finished": finished})
        atomic_write(self.run_dir / "checkpoints" / STATE_FILE, (head[:-1] + ', "jobs": [' + ",\n".join(parts) + "]}").encode())
        if self.array_dir.is_dir():  # only now may arrays the previous state named go
            live = set().union(*(self._fragments[(j.setting_index, j.repetition)][2] for j in jobs))
            for path in self.array_dir.glob("*.npy"):
                if path.stem not in live:
                    path.unlink(missing_ok=True)

    def close(self) -> None:
        self.metrics.close()


def read_state(run_dir: Path) -> dict | None:
    path = run_dir / "checkpoints" / STATE_FILE
    if not path.exists():
        return None
    fix = f"delete {path} to start the run again from the beginning (metrics.csv is rewritten then)"
    arrays = path.parent / ARRAY_DIR

    def resolve(obj: dict):
        if len(obj) == 1 and "__array__" in obj:
            return np.load(arrays / f"{obj['__array__']}.npy", allow_pickle=False)
        if len(obj) == 2 and "__float64__" in obj:
            data = base64.b64decode(obj["__float64__"].encode("ascii"), validate=True)
            return np.frombuffer(data, dtype="<f8").astype(float).reshape(obj["shape"])
        return obj

    try:
        state = json.loads(path.read_text(), object_hook=resolve)
        if state.get("version") != STATE_VERSION or not isinstance(state.get("jobs"), list):
            raise ValueError(f"unknown checkpoint version {state.get('version')!r}")
    except (OSError, ValueError, UnicodeDecodeError) as exc:
        raise PolicySearchError(f"checkpoint {path} is corrupted ({exc}); {fix}") from None
    return state


def restore_jobs(state: dict, config: ExperimentConfig, path: Path) -> list[Job]:
    """Every job of the run, as the checkpoint left it. A function-table job the checkpoint lacks
    starts at iteration 0, or, in a checkpoint of older code (which ran the table's
    cells after every other job and stored their results as ``"cells"``), is done with its result."""
    settings = run_settings(config)
    index = {s.key: i for i, s in enumerate(settings)}
    jobs = []
    try:
        for entry in state["jobs"]:
            i = index[entry["setting"]]
            s = settings[i]
            rng = np.random.default_rng()
            rng.bit_generator.state = entry["rng"]
            opt = restore_optimizer(s.optimizer, entry["optimizer"], task_for(s))
            best = entry.get("best_theta")  # absent from checkpoints of older code
            jobs.append(Job(i, int(entry["repetition"]), s.optimizer, opt, rng, int(entry["iteration"]),
                            int(entry["episodes"]), int(entry["diverged_at"]), bool(entry["done"]),
                            int(entry.get("reached_at", -1)), float(entry.get("best_return", -np.inf)),
                            None if best is None else np.asarray(best, dtype=float)))
        first, have = len(config.settings), {(j.setting_index, j.repetition) for j in jobs}
        stored = legacy_cells(config.function_table, state) if config.function_table is not None else {}
        for i in range(first, len(settings)):
            for rep in range(settings[i].repetitions):
                if (i, rep) not in have:
                    jobs.append(_stored_result(new_job(settings, i, rep), stored.get((i - first, rep))))
    except (KeyError, TypeError, ValueError) as exc:
        raise PolicySearchError(f"checkpoint {path} does not match config.toml ({type(exc).__name__}: {exc}); "
                                "resume needs the run directory exactly as the run left it") from None
    return jobs


def _stored_result(job: Job, evaluations: float | None) -> Job:
    """``job`` done with an old checkpoint's result (None: none stored, the job runs); the
    iteration it ended at was not stored and stays 0."""
    if evaluations is not None:
        job.done = True
        if np.isfinite(evaluations):
            job.episodes, job.reached_at = int(evaluations), 0
    return job


def fresh_start(run_dir: Path, config: ExperimentConfig) -> list[Job]:
    """A header-only metrics.csv and every job at iteration 0."""
    atomic_write(run_dir / "metrics.csv", (",".join(METRIC_COLUMNS) + "\r\n").encode())
    settings = run_settings(config)
    return [new_job(settings, i, r) for i, s in enumerate(settings) for r in range(s.repetitions)]


def sort_metrics(run_dir: Path, settings) -> None:
    """Rewrite metrics.csv in (setting, repetition, iteration) order: the same bytes on every backend."""
    order = {s.key: i for i, s in enumerate(settings)}
    with open(run_dir / "metrics.csv", newline="") as fh:
        reader = csv.reader(fh)
        header = next(reader)
        rows = sorted(reader, key=lambda r: (order[r[0]], int(r[1]), int(r[2])))
    out = io.StringIO()
    writer = csv.writer(out)
    writer.writerow(header)
    writer.writerows(rows)
    atomic_write(run_dir / "metrics.csv", out.getvalue().encode())
