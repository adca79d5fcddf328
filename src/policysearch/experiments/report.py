"""Figures and summary.md for a finished run."""

from __future__ import annotations

import warnings
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from scipy import stats  # noqa: E402

from policysearch.experiments.config import Figure  # noqa: E402
from policysearch.experiments.registry import make_task  # noqa: E402
from policysearch.experiments.rundir import atomic_write  # noqa: E402
from policysearch.experiments.stats import mean_ci, welch_difference  # noqa: E402
from policysearch.tasks.ball_throw import BallThrow  # noqa: E402


def _label(result) -> str:
    label = result.setting.display_label
    if result.n_diverged:
        label += f" ({result.n_diverged}/{result.setting.repetitions} diverged)"
    return label


def draw_curves(ax, run, figure: Figure, legend_size: float = 8) -> None:
    """Mean over repetitions of each iteration's average return, with its 95% CI band.

    Returns on these tasks are negative and span orders of magnitude, so the y axis shows
    the cost ``-return`` on a log scale when every plotted value is negative.
    """
    curves = [run.results[key] for key in figure.settings]
    all_negative = all(np.nanmax(r.mean_return) < 0 for r in curves if np.isfinite(r.mean_return).any())
    sign = -1.0 if all_negative else 1.0
    for res in curves:
        mean, half, _ = mean_ci(res.mean_return)
        x = np.arange(1, mean.size + 1) if figure.x == "iteration" else _episode_axis(res)
        (line,) = ax.plot(x, sign * mean, label=_label(res), lw=1.6)
        if figure.band == "std-minmax":  # as the parameter-exploration paper plots: spread, best, worst
            with np.errstate(invalid="ignore"), warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                half = np.nanstd(res.mean_return, axis=0)
                for extreme in (np.nanmin(res.mean_return, axis=0), np.nanmax(res.mean_return, axis=0)):
                    ax.plot(x, sign * extreme, color=line.get_color(), lw=0.6, alpha=0.6)
        band_lo = np.minimum(sign * (mean - half), sign * (mean + half))
        band_hi = np.maximum(sign * (mean - half), sign * (mean + half))
        if all_negative:  # a band reaching past zero cost cannot be drawn on a log axis
            band_lo = np.where(band_lo > 0, band_lo, np.nan)
        ax.fill_between(x, band_lo, band_hi, color=line.get_color(), alpha=0.2, lw=0)
    if all_negative:
        costs = [-mean_ci(res.mean_return)[0] for res in curves]
        shown = np.concatenate([c[np.isfinite(c) & (c > 0)] for c in costs])
        if shown.size:  # explicit limits: autoscaling a log axis near float max overflows
            ax.set_ylim(0.5 * shown.min(), min(2.0 * shown.max(), 1e300))
        ax.set_yscale("log")
        _clip_exploding(ax, costs)
        ax.set_ylabel("cost = -average return (log scale)")
    else:
        ax.set_ylabel("average return")
    ax.set_xlabel("iteration" if figure.x == "iteration" else "rollouts")
    ax.set_title(figure.title, fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=legend_size)


def _episode_axis(res) -> np.ndarray:
    """Rollouts used after each iteration (equal across repetitions for a fixed batch size)."""
    with np.errstate(invalid="ignore"):
        return np.nanmax(np.where(np.isfinite(res.episodes), res.episodes, -np.inf), axis=0)


def _save(fig, run, name: str) -> list[Path]:
    fig.tight_layout()
    paths = []
    for ext in ("png", "pdf"):
        path = run.run_dir / "figures" / f"{name}.{ext}"
        fig.savefig(path, dpi=120)
        paths.append(path)
    plt.close(fig)
    return paths


def plot_figure(run, figure: Figure) -> list[Path]:
    """One figure of the config as PNG and PDF; returns the paths."""
    fig, ax = plt.subplots(figsize=(7, 4.5))
    draw_curves(ax, run, figure)
    return _save(fig, run, figure.name)


def _draw_best_throw(ax, run) -> None:
    """The learned ball throw of the setting with the best median final return (repetition 0)."""
    def median_final(res):
        final = _final(res)
        return np.median(final[np.isfinite(final)]) if np.isfinite(final).any() else -np.inf

    best = max(run.results.values(), key=median_final)
    task = make_task(best.setting.task, best.setting.task_options)
    if not isinstance(task, BallThrow) or not best.final_means:
        ax.set_visible(False)
        return
    traj = task.rollout(best.final_means[0])
    q = traj.actual[0][:, 0::2]
    elbow = np.stack([np.sin(q[:, 0]), np.cos(q[:, 0])], axis=-1) * task.link_lengths[0]
    for t in range(0, task.release_step + 2, 10):
        ax.plot([0, elbow[t, 0], traj.hand[0, t, 0]], [0, elbow[t, 1], traj.hand[0, t, 1]], color="0.6", lw=1)
    ax.plot(traj.hand[0, :, 0], traj.hand[0, :, 1], color="C0", lw=1, label="hand")
    ax.plot(traj.ball[0, :, 0], traj.ball[0, :, 1], "--", color="C1", lw=1.5, label="ball")
    ax.plot(*traj.ball[0, task.release_step + 1], "o", color="C1", ms=4, label="release")
    ax.plot(*task.goal, "*", color="C3", ms=12, label="target")
    ax.set_aspect("equal")
    ax.set_title(f"learned throw: {best.setting.display_label}, return {traj.returns[0]:.3g}", fontsize=9)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)


def plot_overview(run, figures: tuple[Figure, ...]) -> list[Path]:
    """All of an experiment's figures as panels of one picture (``overview.png``)."""
    cols = min(3, len(figures))
    rows = -(-len(figures) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(6.5 * cols, 4.6 * rows), squeeze=False)
    for ax, figure in zip(axes.flat, figures):
        draw_curves(ax, run, figure, legend_size=6.5)
    spare = list(axes.flat)[len(figures):]
    if spare:
        _draw_best_throw(spare[0], run)
    for ax in spare[1:] if spare else []:
        ax.set_visible(False)
    bands = {f.band for f in figures}
    what = "95% confidence bands" if bands == {"ci95"} else "+-1 std bands, best and worst repetition (thin)"
    fig.suptitle(f"{run.config.name}: mean over repetitions, {what}", fontsize=12)
    return _save(fig, run, "overview")


def _clip_exploding(ax, costs: list[np.ndarray], factor: float = 1e3) -> None:
    """Keep bounded curves readable: cap the axis at ``factor`` x the largest initial cost
    when some curves explode past it and others do not; say so on the plot."""
    start = max(float(np.nanmax(c[:1])) for c in costs if np.isfinite(c[:1]).any())
    top = factor * start
    exploding = [np.nanmax(c) > top for c in costs]
    if any(exploding) and not all(exploding):
        ax.set_ylim(top=top)
        ax.text(0.01, 0.01, f"axis capped at {top:.1e}: curves above it diverged off the chart",
                transform=ax.transAxes, va="bottom", fontsize=7, color="0.3")


def _fmt(x: float) -> str:
    if not np.isfinite(x):
        return "n/a"
    return f"{x:.4g}" if abs(x) < 1e6 else f"{x:.3e}"


def _final(res) -> np.ndarray:
    """Each repetition's average return at its last iteration (NaN if it diverged)."""
    return res.mean_return[:, -1]


def _final_or_worst(res) -> np.ndarray:
    """Final returns with diverged (NaN) repetitions set to -inf: worse than any finite return."""
    final = _final(res)
    return np.where(np.isfinite(final), final, -np.inf)


def iterations_to_target(res, target: float) -> np.ndarray:
    """Per repetition, the first iteration (1-based) whose average return is >= ``target``; inf if never."""
    with np.errstate(invalid="ignore"):
        reached = res.mean_return >= target
    first = np.argmax(reached, axis=1) + 1.0
    return np.where(reached.any(axis=1), first, np.inf)


def episodes_to_target(res, target: float) -> np.ndarray:
    """Per repetition, the rollouts used when the average return first reached ``target``; inf if never."""
    first = iterations_to_target(res, target)
    rows = np.arange(first.size)
    column = np.where(np.isfinite(first), first - 1, 0).astype(int)
    return np.where(np.isfinite(first), res.episodes[rows, column], np.inf)


def _fmt_iterations(values: np.ndarray, limit: int) -> str:
    if not np.isfinite(values).any():
        return f"never in {limit}"
    med = np.median(values)
    low, high = np.min(values), np.max(values)
    return f"{_fmt(med) if np.isfinite(med) else f'>{limit}'} [{_fmt(low)}-{_fmt(high) if np.isfinite(high) else f'>{limit}'}]"


def _settings_table(run) -> list[str]:
    target = run.config.target_return
    head = "| setting | label | initial std | iterations run | diverged | worse than start | final return: mean ± 95% CI | median | final mean std |"
    if target is not None:
        head += f" iterations to reach {_fmt(target)}: median [range] | rollouts to reach {_fmt(target)} |"
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for key, res in run.results.items():
        s = res.setting
        finals = _final(res)
        mean, half, count = mean_ci(finals[:, None])
        std_final = np.nanmean(res.mean_std[:, -1]) if np.isfinite(res.mean_std[:, -1]).any() else np.nan
        reading = _fmt(np.mean(s.std()))
        if s.initial_variance is not None:
            reading += f" (variance {_fmt(np.mean(s.initial_variance))})"
        median = np.median(finals[np.isfinite(finals)]) if np.isfinite(finals).any() else np.nan
        row = (
            f"| `{key}` | {s.display_label} | {reading} | {res.mean_return.shape[1]} | {res.n_diverged}/{s.repetitions} | "
            f"{int(np.sum(finals < res.mean_return[:, 0]))}/{s.repetitions} | "
            f"{_fmt(mean[0])} ± {_fmt(half[0])} (n={count[0]}) | {_fmt(median)} | {_fmt(std_final)} |"
        )
        if target is not None:
            limit = int(np.nanmax(res.episodes)) if np.isfinite(res.episodes).any() else 0
            row += (
                f" {_fmt_iterations(iterations_to_target(res, target), res.mean_return.shape[1])} |"
                f" {_fmt_iterations(episodes_to_target(res, target), limit)} |"
            )
        lines.append(row)
    return lines


def episodes_to_success(res, threshold: float, window: int) -> np.ndarray:
    """Per repetition, rollouts until the running mean of the last ``window`` rollouts' returns
    first reaches ``threshold`` (iterations weighted by their batch sizes); inf if never."""
    out = np.full(res.mean_return.shape[0], np.inf)
    for rep in range(res.mean_return.shape[0]):
        episodes = res.episodes[rep][np.isfinite(res.episodes[rep])]
        if episodes.size == 0:
            continue
        batch = np.diff(np.concatenate([[0.0], episodes]))
        total = np.cumsum(batch * res.mean_return[rep, : episodes.size])
        for i, count in enumerate(episodes):
            if count < window:
                continue
            start = np.searchsorted(episodes, count - window, side="right")  # iterations inside the window
            inside = total[i] - (total[start - 1] if start > 0 else 0.0)
            if inside / (count - (episodes[start - 1] if start > 0 else 0.0)) >= threshold:
                out[rep] = count
                break
    return out


def _success_table(run) -> list[str]:
    cfg = run.config
    names = list(cfg.success)
    lines = [
        "",
        "## Success",
        "",
        f"Rollouts until the running mean of the last {cfg.success_window} rollouts' returns first reaches the "
        "threshold: median [min-max] over the repetitions that got there, and how many did.",
        "",
        "| setting | " + " | ".join(f"{n} (return >= {_fmt(cfg.success[n])})" for n in names) + " |",
        "|---|" + "---|" * len(names),
    ]
    for key, res in run.results.items():
        cells = []
        for name in names:
            reached = episodes_to_success(res, cfg.success[name], cfg.success_window)
            ok = reached[np.isfinite(reached)]
            text = f"{_fmt(np.median(ok))} [{_fmt(ok.min())}-{_fmt(ok.max())}]" if ok.size else "never"
            cells.append(f"{text} ({ok.size}/{reached.size})")
        lines.append(f"| `{key}` | " + " | ".join(cells) + " |")
    return lines


def _comparison_rows(run) -> list[str]:
    lines = []
    for comp in run.config.comparisons:
        better, worse = run.results[comp.better], run.results[comp.worse]
        if comp.metric == "final":
            a, b = _final_or_worst(better), _final_or_worst(worse)  # higher is better
            shown = f"final return, median: {_fmt(np.median(a))} / {_fmt(np.median(b))}"
            ma, mb = np.median(a), np.median(b)
            diff, half = welch_difference(a, b)
            if np.isfinite(ma) and np.isfinite(mb) and ma < 0 and mb < 0:
                effect = f"cost ratio {_fmt(mb / ma)}x; mean difference {_fmt(diff)} ± {_fmt(half)}"
            else:
                effect = f"diverged: {better.n_diverged} / {worse.n_diverged} of {len(a)} repetitions"
        else:
            target = run.config.target_return
            ia, ib = episodes_to_target(better, target), episodes_to_target(worse, target)
            a, b = -ia, -ib  # fewer rollouts is better
            shown = f"rollouts to {_fmt(target)}, median: {_fmt(np.median(ia))} / {_fmt(np.median(ib))}".replace("n/a", "never")
            if np.isfinite(np.median(ia)) and np.isfinite(np.median(ib)):
                effect = f"{_fmt(np.median(ib) / np.median(ia))}x fewer rollouts"
            else:
                effect = f"reached the target in {int(np.isfinite(ia).sum())} / {int(np.isfinite(ib).sum())} of {len(ia)} repetitions"
        p = float(stats.mannwhitneyu(a, b, alternative="greater").pvalue)
        p_reverse = float(stats.mannwhitneyu(b, a, alternative="greater").pvalue)
        verdict = "yes" if p < 0.05 else ("no, reversed" if p_reverse < 0.05 else "not significant")
        lines.append(f"| {comp.claim} (`{comp.better}` vs `{comp.worse}`) | {shown} | {effect} | {p:.2g} | {verdict} |")
    return lines


def summary_markdown(run) -> str:
    cfg = run.config
    lines = [f"# {cfg.name}", ""]
    if cfg.description:
        lines += [cfg.description.strip(), ""]
    if run.results:
        lines += [
            "Final return = each repetition's average return over the last iteration's rollouts; "
            "mean and 95% Student-t confidence interval over the repetitions that did not diverge. "
            "*diverged*: the search distribution or the returns became NaN/inf, which ended the repetition; "
            "*worse than start*: finite, but the last iteration's average return is below the first's.",
            "",
            *_settings_table(run),
        ]
    if cfg.comparisons:
        lines += [
            "",
            "## Comparisons",
            "",
            "Better / worse setting. A diverged repetition counts as worse than any finite one and a run that "
            "never reaches the target as slower than any that does. A claim holds when a one-sided "
            "Mann-Whitney U test over the repetitions gives p < 0.05 (robust to the heavy tails of "
            "diverging runs).",
            "",
            "| claim | better / worse | effect | p | holds |",
            "|---|---|---|---|---|",
            *_comparison_rows(run),
        ]
    if cfg.success and run.results:
        lines += _success_table(run)
    if run.function_table:
        lines += ["", "## Test functions", "", run.function_table.rstrip()]
    if run.figures:
        lines += ["", "## Figures", ""]
        lines += [f"![{p.stem}](figures/{p.name})" for p in run.figures if p.suffix == ".png"]
    return "\n".join(lines) + "\n"


def write_report(run) -> None:
    """Write every figure of the config (or one with all settings) and summary.md."""
    figures = run.config.figures or ((Figure(run.config.name, run.config.name, tuple(run.results)),) if run.results else ())
    run.figures = [p for figure in figures for p in plot_figure(run, figure)]
    if len(figures) > 1:
        run.figures += plot_overview(run, figures)
    atomic_write(run.summary_path, summary_markdown(run).encode())
