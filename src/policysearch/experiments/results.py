"""Results read back from a run directory: per-setting arrays of what metrics.csv holds, the
final search-distribution means from the checkpoint, and ``load_run``."""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from policysearch.errors import PolicySearchError
from policysearch.experiments.config import ExperimentConfig, Setting, load_config
from policysearch.experiments.jobs import Job, optimizer_stop
from policysearch.experiments.journal import METRIC_COLUMNS, STATE_FILE, read_state, restore_jobs
from policysearch.experiments.rundir import read_task_warnings


@dataclass
class SettingResult:
    """Per-iteration metrics of one setting; arrays are ``(R, I)``, NaN after a divergence."""

    setting: Setting
    episodes: np.ndarray  # cumulative rollouts after each iteration
    mean_return: np.ndarray  # average return of the iteration's rollouts
    max_return: np.ndarray  # best return of the iteration's rollouts
    mean_std: np.ndarray  # mean exploration std after the iteration's update
    diverged_at: np.ndarray  # (R,) iteration index of divergence, -1 if none
    final_means: list = field(default_factory=list)  # (R,) final search-distribution means
    # (R,) why each repetition ended, for optimizers whose stopping rules are on (CMA-ES by default,
    # any with stop_rules=True): the rules that stopped it ("tolfun", "tolx+noeffectcoord", ...),
    # else "budget", "target", "diverged" or "unfinished"; None for others or without a checkpoint
    stop_reasons: list | None = None
    best_samples: list = field(default_factory=list)  # (R,) each repetition's best sample (None: none kept)
    best_returns: np.ndarray | None = None  # (R,) its return, -inf where none was kept

    @property
    def n_diverged(self) -> int:
        return int(np.sum(self.diverged_at >= 0))


@dataclass
class RunResult:
    run_dir: Path
    config: ExperimentConfig
    results: dict[str, SettingResult]
    figures: list[Path] = field(default_factory=list)
    function_table: str | None = None  # markdown, when the config asked for one
    task_warnings: dict = field(default_factory=dict)  # {kind: episodes} from warnings.json
    final_test: dict = field(default_factory=dict)  # {setting: scores (R,)} when the config has a final_test
    final_baselines: list = field(default_factory=list)  # [(task, label, score)] of final_test's baselines
    videos: list[Path] = field(default_factory=list)  # what the report rendered (config.video)

    @property
    def summary_path(self) -> Path:
        return self.run_dir / "summary.md"

    def policy(self, setting: str | None = None, repetition: int | None = None, which: str = "final") -> np.ndarray:
        """Learned parameters ``(d,)``: the final search-distribution mean (``which="final"``) or the
        best sample seen (``"best-sample"``) of ``repetition`` of ``setting``. Defaults: the setting
        with the best median final return, and its repetition with the best final (or best-sample) return."""
        key = setting if setting is not None else best_setting(self)
        if key not in self.results:
            raise ValueError(f"setting {key!r} is not in this run; its settings: {', '.join(self.results)}")
        res = self.results[key]
        if which not in POLICY_KINDS:
            raise ValueError(f"which must be 'final' (the final mean) or 'best-sample' (the best sample), got {which!r}")
        kept = res.final_means if which == "final" else res.best_samples
        if not kept or all(k is None for k in kept):
            raise ValueError(f"setting {key!r} kept no {'final mean' if which == 'final' else 'best sample'} "
                             "(a run without a checkpoint, or a step-based learner: use which='final')")
        if repetition is None:
            repetition = best_repetition(res, which)
        if not 0 <= repetition < len(kept) or kept[repetition] is None:
            raise ValueError(f"setting {key!r} has no {which} policy for repetition {repetition} "
                             f"(repetitions 0..{len(kept) - 1})")
        return np.array(kept[repetition], dtype=float)


def read_config(run_dir: Path) -> ExperimentConfig:
    if not (run_dir / "config.toml").is_file():
        raise PolicySearchError(f"{str(run_dir)!r} is not a readable run directory: it has no config.toml "
                                "(give a directory that policysearch run or reproduce wrote)")
    try:
        return load_config(run_dir / "config.toml", run_directory=True)
    except PolicySearchError as exc:
        raise PolicySearchError(f"{str(run_dir)!r} is not a readable run directory: {exc}") from None


def result_from_disk(run_dir: Path, config: ExperimentConfig, jobs: list[Job] | None,
                      committed_bytes: int | None = None) -> RunResult:
    """Results from metrics.csv, read up to ``committed_bytes`` (what the checkpoint covers: rows a
    kill left past it, perhaps half-written, are not results)."""
    try:
        with open(run_dir / "metrics.csv", "rb") as fh:
            text = fh.read(committed_bytes if committed_bytes is not None else -1).decode()
        rows = list(csv.DictReader(io.StringIO(text, newline="")))
    except OSError as exc:
        raise PolicySearchError(f"{str(run_dir)!r} is not a readable run directory (metrics.csv): {exc}") from None
    results = {}
    for index, setting in enumerate(config.settings):
        mine = [r for r in rows if r["setting"] == setting.key]
        iters = max((int(r["iteration"]) for r in mine), default=-1) + 1
        arrays = {c: np.full((setting.repetitions, max(iters, 1)), np.nan) for c in METRIC_COLUMNS[3:]}
        for r in mine:
            for column, values in arrays.items():
                values[int(r["repetition"]), int(r["iteration"])] = float(r[column])
        diverged_at, finals, reasons, bests = np.full(setting.repetitions, -1), [], None, []
        best_returns = np.full(setting.repetitions, -np.inf) if jobs else None
        for job in sorted((j for j in jobs or [] if j.setting_index == index), key=lambda j: j.repetition):
            diverged_at[job.repetition] = job.diverged_at
            finals.append(np.asarray(job.optimizer.mean, dtype=float).copy())
            bests.append(job.best_theta)
            best_returns[job.repetition] = job.best_return
            if getattr(job.optimizer, "stopping_enabled", False):  # rules on, or an evaluation limit
                reasons = reasons or ["unfinished"] * setting.repetitions
                reasons[job.repetition] = _stop_reason(job)
        results[setting.key] = SettingResult(
            setting, arrays["episodes"], arrays["mean_return"], arrays["max_return"], arrays["mean_std"], diverged_at, finals,
            reasons, bests, best_returns,
        )
    table = (run_dir / "function_table.md").read_text() if (run_dir / "function_table.md").exists() else None
    return RunResult(run_dir, config, results, function_table=table, task_warnings=read_task_warnings(run_dir))


def _stop_reason(job: Job) -> str:
    """Why a job ended: its optimizer's stopping rules (joined by "+"), else the runner's reason."""
    rules = optimizer_stop(job.optimizer)
    if rules:
        return "+".join(rules)
    if job.diverged_at >= 0:
        return "diverged"
    if job.reached_at >= 0:
        return "target"
    return "budget" if job.done else "unfinished"


def load_run(run_dir: str | Path) -> RunResult:
    """Rebuild a run's results from its directory (config.toml, metrics.csv, checkpoints/state.json)."""
    run_dir = Path(run_dir)
    config = read_config(run_dir)
    state = read_state(run_dir)
    if state is None:
        return result_from_disk(run_dir, config, None)
    jobs = restore_jobs(state, config, run_dir / "checkpoints" / STATE_FILE)
    return result_from_disk(run_dir, config, jobs, int(state["metrics_bytes"]))


# ---- per-repetition views (the figures and summary.md read results through these) --------------
def iterations_recorded(res) -> np.ndarray:
    """Iterations each repetition finished: its metrics rows (the arrays are NaN after them)."""
    return np.sum(~np.isnan(res.episodes), axis=1)


def last_value(values: np.ndarray, counts: np.ndarray) -> np.ndarray:
    rows = np.arange(values.shape[0])
    return np.where(counts > 0, values[rows, np.maximum(counts - 1, 0)], np.nan)


def final_returns(res) -> np.ndarray:
    """Each repetition's average return at the last iteration it finished; NaN if it diverged
    (its last rows are the run-up to the divergence, not a result) or finished none."""
    final = last_value(res.mean_return, iterations_recorded(res))
    return np.where(res.diverged_at >= 0, np.nan, final)


def final_or_worst(res) -> np.ndarray:
    """Final returns with diverged (NaN) repetitions set to -inf: worse than any finite return."""
    final = final_returns(res)
    return np.where(np.isfinite(final), final, -np.inf)


def finished_repetitions(res) -> np.ndarray:
    """Per repetition: did it reach its setting's iterations, rollout budget or ``stop_below``
    target (its last iteration's best sample below it), stop by its optimizer's rules, or diverge?"""
    s, counts = res.setting, iterations_recorded(res)
    done = counts >= s.iterations
    if getattr(res, "stop_reasons", None) is not None:
        done |= np.array([r != "unfinished" for r in res.stop_reasons])
    if s.episodes is not None:
        done |= last_value(res.episodes, counts) >= s.episodes
    if s.stop_below is not None:
        done |= -last_value(res.max_return, counts) < s.stop_below
    return done | (res.diverged_at >= 0)


def returns_with_divergence(res) -> np.ndarray:
    """Average returns with -inf from each repetition's divergence on: it counts as the worst, not as gone."""
    values = res.mean_return.copy()
    for rep, at in enumerate(res.diverged_at):
        if at >= 0:
            values[rep, min(int(at), values.shape[1]):] = -np.inf
    return values


def stop_lines(run) -> list[str]:
    """Why the repetitions of each setting whose optimizer's stopping rules are on ended:
    "stopped: tolfun 3/10, budget 7/10"; nothing for other optimizers."""
    lines = []
    for key, res in run.results.items():
        reasons = getattr(res, "stop_reasons", None)
        if reasons is None:
            continue
        counts: dict[str, int] = {}
        for reason in reasons:
            counts[reason] = counts.get(reason, 0) + 1
        parts = ", ".join(f"{reason} {n}/{len(reasons)}" for reason, n in sorted(counts.items(), key=lambda kv: -kv[1]))
        lines.append(f"- `{key}` stopped: {parts}")
    if not lines:
        return []
    return ["", "Why repetitions ended, for optimizers whose stopping rules are on (pycma's rules; CMA-ES by "
            "default, others with stop_rules = true; e.g. *tolfun*: the recent best and the last iteration's "
            "returns all lie within 1e-11; *tolx*: the search std fell below 1e-11 of the initial one; see "
            "`policysearch.search.stopping`). *budget*: the setting's iterations or rollouts ran out; *target*: "
            "its stop_below was reached.", "", *lines]


def best_repetition(res, which: str = "final") -> int:
    """The repetition with the best final return (``which="final"``) or best sample
    (``"best-sample"``); 0 where none is finite."""
    final = final_returns(res) if which == "final" else res.best_returns
    if final is None:
        return 0
    return int(np.argmax(np.where(np.isfinite(final), final, -np.inf)))


def best_setting(run: RunResult) -> str:
    """The key of the setting with the best median final return (diverged repetitions left out)."""
    def median_final(res):
        final = final_returns(res)
        return np.median(final[np.isfinite(final)]) if np.isfinite(final).any() else -np.inf

    return max(run.results, key=lambda key: median_final(run.results[key]))


POLICY_FILE = "policies.npz"
POLICY_KINDS = ("final", "best-sample")  # RunResult.policy(which=...): the final mean, the best sample


def policies_npz(run: RunResult) -> bytes:
    """``policies.npz``: per setting ``<key>::final_mean`` ``(R, d)`` (each repetition's final
    search-distribution mean), ``<key>::best_sample`` ``(R, d)`` and ``<key>::best_return`` ``(R,)``
    (its best sample and that sample's return); NaN rows where a repetition kept none."""
    arrays = {}
    for key, res in run.results.items():
        kept = [m for m in res.final_means if m is not None]
        if not kept:
            continue
        dim = np.asarray(kept[0]).shape[0]

        def stacked(items):
            return np.array([np.full(dim, np.nan) if m is None else np.asarray(m, dtype=float) for m in items])

        arrays[f"{key}::final_mean"] = stacked(res.final_means)
        if res.best_returns is not None:
            arrays[f"{key}::best_sample"] = stacked(res.best_samples)
            arrays[f"{key}::best_return"] = np.asarray(res.best_returns, dtype=float)
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    return buffer.getvalue()
