"""Figures and summary.md for a run, finished or stopped part-way (NaN-filled repetitions).

matplotlib and scipy are imported by the functions that use them: the CLI imports this
module, and ``policysearch --help`` must not pay for them.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from policysearch.experiments.config import Figure
from policysearch.experiments.rundir import atomic_write

_PLT = None
LEGEND_GAP_PT = 34  # below the axes: clears the x tick labels and the x label
CAP_FACTOR = 1e3  # a log axis shows at most this multiple of the largest starting cost when some curves explode
NOISY_INK = 20.0  # axis heights of vertical path: above it a curve is drawn thin and faint, or it paints over its neighbours


def _pyplot():
    """matplotlib.pyplot with the Agg backend, imported on first use."""
    global _PLT
    if _PLT is None:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        _PLT = plt
    return _PLT


def _render(config, text: str, keys=None) -> str:
    """Preset text with its run-size placeholders ({repetitions}, ...) filled in for what ran."""
    render = getattr(config, "render", None)  # older configs have no placeholders
    return render(text, keys) if render is not None else text


# ---- per-repetition views ------------------------------------------------------------------------
def _recorded(res) -> np.ndarray:
    """Iterations each repetition finished: its metrics rows (the arrays are NaN after them)."""
    return np.sum(~np.isnan(res.episodes), axis=1)


def _last(values: np.ndarray, counts: np.ndarray) -> np.ndarray:
    rows = np.arange(values.shape[0])
    return np.where(counts > 0, values[rows, np.maximum(counts - 1, 0)], np.nan)


def _final(res) -> np.ndarray:
    """Each repetition's average return at the last iteration it finished; NaN if it diverged
    (its last rows are the run-up to the divergence, not a result) or finished none."""
    final = _last(res.mean_return, _recorded(res))
    return np.where(res.diverged_at >= 0, np.nan, final)


def _final_or_worst(res) -> np.ndarray:
    """Final returns with diverged (NaN) repetitions set to -inf: worse than any finite return."""
    final = _final(res)
    return np.where(np.isfinite(final), final, -np.inf)


def _complete(res) -> np.ndarray:
    """Per repetition: did it reach its setting's iterations or rollout budget (or diverge)?"""
    s, counts = res.setting, _recorded(res)
    done = counts >= s.iterations
    if s.episodes is not None:
        done |= _last(res.episodes, counts) >= s.episodes
    return done | (res.diverged_at >= 0)


def _with_divergence(res) -> np.ndarray:
    """Average returns with -inf from each repetition's divergence on: it counts as the worst, not as gone."""
    values = res.mean_return.copy()
    for rep, at in enumerate(res.diverged_at):
        if at >= 0:
            values[rep, min(int(at), values.shape[1]):] = -np.inf
    return values


# ---- figures -------------------------------------------------------------------------------------
def _label(setting, others=()) -> str:
    """Legend text: the setting's label, or "optimizer on task" when it has none."""
    if setting.label:
        return setting.label
    text = f"{setting.optimizer} on {setting.task}"
    if any(o is not setting and not o.label and (o.optimizer, o.task) == (setting.optimizer, setting.task) for o in others):
        text += f" ({setting.key})"
    return text


def _curve(res, band: str) -> dict:
    """One setting's line and band in return space.

    Without divergences: mean and 95% CI (or +-1 std, best and worst for "std-minmax"). With
    any: the median and interquartile range, a diverged repetition counting as -inf from its
    divergence on, so the curve cannot "recover" because the worst repetitions left the mean.
    """
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        if res.n_diverged:
            values = _with_divergence(res)
            centre = np.nanmedian(values, axis=0)
            low, high = (np.nanpercentile(values, q, axis=0, method="nearest") for q in (25, 75))
            out = {"kind": "median", "centre": centre, "low": low, "high": high}
        else:
            from policysearch.experiments.stats import mean_ci

            values = res.mean_return
            centre, half, _ = mean_ci(values)
            if band == "std-minmax":
                half = np.nanstd(values, axis=0)
            out = {"kind": "mean", "centre": centre, "low": centre - half, "high": centre + half, "half": half}
        if band == "std-minmax":
            out["extremes"] = (np.nanmin(values, axis=0), np.nanmax(values, axis=0))
    return out


def _to_cost(curve: dict) -> dict:
    """The curve as cost = -return for a log axis. A mean's band is drawn as mean x/÷ (1 + half/mean):
    the CI's upper edge, mirrored in log space, so a wide band stays above zero instead of
    running to the bottom of the axis (it equals mean - half while the band is narrow)."""
    out = dict(curve)
    centre = -curve["centre"]
    out["centre"] = centre
    if curve["kind"] == "mean":
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            ratio = 1.0 + np.abs(curve["half"]) / centre
            out["low"], out["high"] = centre / ratio, centre * ratio
    else:
        out["low"], out["high"] = -curve["high"], -curve["low"]
    if "extremes" in curve:
        out["extremes"] = tuple(-e for e in curve["extremes"])
    return out


def _first(values: np.ndarray) -> float:
    finite = values[np.isfinite(values)]
    return float(finite[0]) if finite.size else np.nan


def _value_range(curves: list[dict]) -> tuple[float, float]:
    values = np.concatenate([c["centre"][np.isfinite(c["centre"])] for c in curves])
    return (float(values.min()), float(values.max())) if values.size else (0.0, 1.0)


def _log_limits(curves: list[dict]) -> tuple[float, float, bool]:
    """(bottom, top, capped) of a cost axis: every starting cost inside it; the top capped at
    CAP_FACTOR x the largest start when some curves explode past that and others do not."""
    starts = [s for s in (_first(c["centre"]) for c in curves) if np.isfinite(s) and s > 0]
    lines = [c["centre"][np.isfinite(c["centre"]) & (c["centre"] > 0)] for c in curves]
    lows = [c["low"][np.isfinite(c["low"]) & (c["low"] > 0)] for c in curves]
    shown = np.concatenate(lines + [np.asarray(starts)])
    if shown.size == 0:
        return 0.1, 10.0, False
    bottom = float(np.concatenate([shown] + lows).min())
    top = float(shown.max())
    peaks = [np.nanmax(c["centre"]) if np.any(~np.isnan(c["centre"])) else -np.inf for c in curves]
    cap = CAP_FACTOR * max(starts) if starts else np.inf
    exploding = [p > cap for p in peaks]
    if any(exploding) and not all(exploding):
        top = cap
    else:
        cap = None
    top = min(top, 1e290)  # padding or ticks near float max overflow
    pad = 0.04 * max(np.log10(top / bottom), 0.2)  # in decades: no curve on an edge
    bottom, top = bottom / 10**pad, top if top == cap else top * 10**pad
    return bottom, top, any(p > top for p in peaks)


def _ink(y: np.ndarray, log: bool, limits: tuple[float, float]) -> float:
    """Vertical path length of a curve inside the axis, in axis heights: a noisy curve of many
    points paints an area (one that leaves the axis does not)."""
    with np.errstate(invalid="ignore", divide="ignore"):
        t, lo, hi = (np.log10(y), *np.log10(limits)) if log else (y, *limits)
        steps = np.abs(np.diff(np.clip(t[np.isfinite(t)], lo, hi)))
    return float(steps.sum()) / (hi - lo) if steps.size and hi > lo else 0.0


def _styles(results: list, curves: list[dict], log: bool, limits: tuple[float, float]) -> list[dict]:
    """Line style per curve, so that none hides another.

    Where a figure shows both readings of the initial spread (std vs variance), the
    variance reading is dashed: such pairs often coincide. Figures of many curves cycle
    dash patterns. Noisy curves (much ink) are thin, faint and below the others.
    """
    mixed = len({r.setting.initial_variance is None for r in results}) > 1
    patterns = ["-", "--", "-.", (0, (1, 1))]
    ink = [_ink(c["centre"], log, limits) for c in curves]
    order = np.argsort(np.argsort(ink))  # 0 = least ink
    styles = []
    for i, res in enumerate(results):
        if mixed:
            ls = "--" if res.setting.initial_variance is not None else "-"
        else:
            ls = patterns[i % len(patterns)] if len(results) > 6 else "-"
        noisy = ink[i] > NOISY_INK
        ls = "-" if noisy else ls
        # dashed above solid, so a solid curve under a coinciding dashed one shows in its gaps
        zorder = 3.0 - order[i] / max(len(results), 1) + (ls != "-")
        styles.append({"ls": ls, "lw": 0.7 if noisy else 1.6, "alpha": 0.65 if noisy else 1.0, "zorder": zorder})
    return styles


def _legend_below(ax, handles, labels, size: float, notes=()):
    """Legend under the axes (off the data), ``notes`` as its title; two columns where they fit."""
    from matplotlib.transforms import offset_copy

    below = offset_copy(ax.transAxes, fig=ax.figure, y=-LEGEND_GAP_PT, units="points")
    for ncol in (2, 1):
        legend = ax.legend(handles, labels, loc="upper center", bbox_to_anchor=(0.5, 0.0), bbox_transform=below,
                           ncol=ncol, fontsize=size, frameon=False, handlelength=2.6,
                           title="\n".join(notes) or None, title_fontsize=size)
        width = legend.get_window_extent(ax.figure.canvas.get_renderer()).width
        if ncol == 1 or width <= 1.1 * ax.get_window_extent().width:
            return legend


def draw_curves(ax, run, figure: Figure, legend_size: float = 8) -> None:
    """Each setting's learning curve (see ``_curve``) with its band, legend below the axes.

    Returns on these tasks are negative and span orders of magnitude, so the y axis shows
    the cost ``-return`` on a log scale when every plotted value is negative.
    """
    results = [run.results[key] for key in figure.settings]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        log = all(np.nanmax(r.mean_return) < 0 for r in results if np.isfinite(r.mean_return).any())
    curves = [_curve(res, figure.band) for res in results]
    if log:
        curves = [_to_cost(c) for c in curves]
    bottom, top, capped = _log_limits(curves) if log else (None, None, False)
    styles = _styles(results, curves, log, (bottom, top) if log else _value_range(curves))
    settings = [r.setting for r in results]
    handles, labels, ends = [], [], []
    for res, curve, style in zip(results, curves, styles):
        x = np.arange(1, res.mean_return.shape[1] + 1) if figure.x == "iteration" else _episode_axis(res)
        y = curve["centre"].copy()
        worst = np.isinf(y)  # a median past half the repetitions diverged: the curve ends there
        at = int(np.argmax(worst)) if worst.any() else None
        if at is not None:
            y[at:] = np.nan
        (line,) = ax.plot(x, y, **style)
        color = line.get_color()
        if at is not None:
            ends.append((x[at], color))
        label = _label(res.setting, settings)
        if curve["kind"] == "median":
            label += f" (median, IQR band; {res.n_diverged}/{res.setting.repetitions} diverged)"
        handles.append(line)
        labels.append(label)
        low, high = curve["low"], curve["high"]
        if log:  # a band edge at zero or infinite cost cannot be drawn on a log axis: hold it at the edge
            low = np.where(np.isfinite(low) & (low > 0), low, np.nan)
            high = np.where(np.isnan(high), np.nan, np.minimum(high, top * 2))
        ax.fill_between(x, np.minimum(low, high), np.maximum(low, high), color=color, alpha=0.15, lw=0, zorder=1)
        for extreme in curve.get("extremes", ()):
            ax.plot(x, extreme, color=color, lw=0.5, alpha=0.6, ls=style["ls"], zorder=1.5)
    if log:
        ax.set_ylim(bottom, top)  # explicit, and before the scale: autoscaling near float max overflows
        ax.set_yscale("log")
        ax.set_ylabel("cost = -average return (log scale)")
    else:
        ax.set_ylabel("average return")
    limits = ax.get_ylim()
    edge = limits[1] if log else limits[0]  # the worse end of the axis
    marker = "^" if log else "v"
    for x_end, color in ends:
        if np.isfinite(x_end):
            ax.plot([x_end], [edge], marker=marker, color=color, ms=7, clip_on=False, zorder=5)
    ax.set_ylim(limits)  # the markers sit on the edge; they must not move it
    notes = []  # said on the plot, above the legend entries
    if ends:
        notes.append(f"{'▲' if log else '▼'} at the edge: the median diverged (over half of the repetitions had)")
    if capped:
        notes.append(f"axis capped at {top:.1e} ({CAP_FACTOR:.0f}x the start): curves above it left the chart")
    ax.set_xlabel("iteration" if figure.x == "iteration" else "rollouts")
    ax.set_title(_render(run.config, figure.title, figure.settings), fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    _legend_below(ax, handles, labels, legend_size, notes)


def _episode_axis(res) -> np.ndarray:
    """Rollouts used after each iteration (equal across repetitions for a fixed batch size)."""
    with np.errstate(invalid="ignore"):
        return np.nanmax(np.where(np.isfinite(res.episodes), res.episodes, -np.inf), axis=0)


def _legend_rows(figure: Figure) -> int:
    return len(figure.settings) + 2  # room for the notes a figure may add


def _save(fig, run, name: str) -> list[Path]:
    paths = []
    for ext in ("png", "pdf"):
        path = run.run_dir / "figures" / f"{name}.{ext}"
        fig.savefig(path, dpi=120)
        paths.append(path)
    _pyplot().close(fig)
    return paths


def plot_figure(run, figure: Figure) -> list[Path]:
    """One figure of the config as PNG and PDF; returns the paths."""
    fig, ax = _pyplot().subplots(figsize=(7, 4.2 + 0.14 * _legend_rows(figure)), layout="constrained")
    draw_curves(ax, run, figure)
    return _save(fig, run, figure.name)


def _draw_best_throw(ax, run) -> None:
    """The learned ball throw of the setting with the best median final return (repetition 0)."""
    from policysearch.experiments.registry import make_task
    from policysearch.tasks.ball_throw import BallThrow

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
        ax.plot([0, elbow[t, 0], traj.hand[0, t, 0]], [0, elbow[t, 1], traj.hand[0, t, 1]], color="0.6", lw=1,
                label="arm every 10 steps" if t == 0 else None)
    ax.plot(traj.hand[0, :, 0], traj.hand[0, :, 1], color="C0", lw=1, label="hand")
    ax.plot(traj.ball[0, :, 0], traj.ball[0, :, 1], "--", color="C1", lw=1.5, label="ball")
    ax.plot(*traj.ball[0, task.release_step + 1], "o", color="C1", ms=4, label="release")
    ax.plot(*task.goal, "*", color="C3", ms=12, label="target")
    ax.set_aspect("equal")
    ax.set_title(f"learned throw: {_label(best.setting)}, return {traj.returns[0]:.3g}", fontsize=9)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.02, 0.5), frameon=False)  # beside, not on, the arm


def plot_overview(run, figures: tuple[Figure, ...]) -> list[Path]:
    """All of an experiment's figures as panels of one picture (``overview.png``)."""
    cols = min(3, len(figures))
    rows = -(-len(figures) // cols)
    legend = max(_legend_rows(f) for f in figures)
    fig, axes = _pyplot().subplots(rows, cols, figsize=(6.5 * cols, (4.4 + 0.11 * legend) * rows), squeeze=False,
                                   layout="constrained")
    for ax, figure in zip(axes.flat, figures):
        draw_curves(ax, run, figure, legend_size=6.5)
    spare = list(axes.flat)[len(figures):]
    if spare:
        _draw_best_throw(spare[0], run)
    for ax in spare[1:] if spare else []:
        ax.set_visible(False)
    bands = {f.band for f in figures}
    what = "95% confidence bands" if bands == {"ci95"} else "+-1 std bands, best and worst repetition (thin)"
    title = f"{run.config.name}: mean over repetitions, {what}"
    if any(run.results[k].n_diverged for f in figures for k in f.settings):
        title += "\nsettings with diverged repetitions: median and interquartile band, a diverged repetition counting as worst"
    fig.suptitle(title, fontsize=12)
    return _save(fig, run, "overview")


def default_figure(config) -> Figure:
    """The figure of a config that names none (``policysearch run``): every setting, titled by what ran."""
    settings = config.settings
    tasks = ", ".join(dict.fromkeys(s.task for s in settings))
    optimizers = ", ".join(dict.fromkeys(s.optimizer for s in settings))

    def common(items):  # the (key, value) pairs every setting shares
        shared = [set((k, repr(v)) for k, v in items(s)) for s in settings]
        return [(k, v) for k, v in items(settings[0]) if all((k, repr(v)) in sh for sh in shared)]

    def words(pairs):
        return [f"{k.replace('_', ' ')} {v:g}" if isinstance(v, float) else f"{k.replace('_', ' ')} {v}" for k, v in pairs]

    options = words(common(lambda s: s.optimizer_options.items()))
    options += words(common(lambda s: [("variance", s.initial_variance)] if s.initial_variance is not None else [("std", s.initial_std)]))
    task_options = words(common(lambda s: s.task_options.items()))
    title = tasks + (f" ({', '.join(task_options)})" if task_options else "") + f": {optimizers}"
    if options:
        title += f" ({', '.join(options)})"
    return Figure(config.name, title, tuple(s.key for s in settings))


# ---- summary.md ----------------------------------------------------------------------------------
def _fmt(x: float) -> str:
    if not np.isfinite(x):
        return "n/a"
    return f"{x:.4g}" if abs(x) < 1e6 else f"{x:.3e}"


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


def _span(values) -> str:
    lo, hi = int(np.min(values)), int(np.max(values))
    return f"{lo}" if lo == hi else f"{lo}-{hi}"


def _iterations_run(res, ok: np.ndarray) -> str:
    """Iterations the non-diverged repetitions finished, "37 of 100" where the run stopped early."""
    s, counts = res.setting, _recorded(res)
    if not ok.any():
        return "n/a (all diverged)"
    text = _span(counts[ok])
    if _complete(res)[ok].all():
        return text
    if s.episodes is None:
        return f"{text} of {s.iterations}"
    used = np.nan_to_num(_last(res.episodes, counts)[ok])
    return f"{text} ({_span(used)} of {s.episodes} rollouts)"


def _diverged(res) -> str:
    text = f"{res.n_diverged}/{res.setting.repetitions}"
    if res.n_diverged:  # 1-based, as the figures: the iteration whose update failed
        text += f" (in iteration {_span(res.diverged_at[res.diverged_at >= 0] + 1)})"
    return text


def _settings_table(run) -> list[str]:
    from policysearch.experiments.stats import mean_ci

    target = run.config.target_return
    head = ("| setting | label | initial std | iterations run | diverged | worse than start (of n) | "
            "final return: mean ± 95% CI (n) | median | final mean std |")
    if target is not None:
        head += f" iterations to reach {_fmt(target)}: median [range] | rollouts to reach {_fmt(target)} |"
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for key, res in run.results.items():
        s = res.setting
        counts = _recorded(res)
        ok = res.diverged_at < 0
        finals = _final(res)
        have = ok & (counts > 0)  # the n repetitions every final-return column is over
        if s.std() is None:  # a step-based learner: action noise, not a parameter std
            reading = "action noise " + (_fmt(np.mean(s.exploration_std)) if s.exploration_std is not None else "default")
        else:
            reading = _fmt(np.mean(s.std()))
        if s.initial_variance is not None:
            reading += f" (variance {_fmt(np.mean(s.initial_variance))})"
        if have.any():
            mean, half, _ = mean_ci(finals[have][:, None])
            n = int(have.sum())
            worse = int(np.sum(finals[have] < res.mean_return[have, 0]))
            std_final = np.nanmean(_last(res.mean_std, counts)[have])
            cells = [f"{worse}/{n}", f"{_fmt(mean[0])} ± {_fmt(half[0])} (n={n})", _fmt(np.median(finals[have])),
                     _fmt(std_final)]
        else:
            why = "n/a (all diverged)" if not ok.any() else "n/a (no iteration finished)"
            cells = ["n/a", why, "n/a", "n/a"]
        row = f"| `{key}` | {s.display_label} | {reading} | {_iterations_run(res, ok)} | {_diverged(res)} | " + " | ".join(cells) + " |"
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
    from scipy import stats

    from policysearch.experiments.stats import welch_difference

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
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # all-tied samples (e.g. both never reach the target)
            p = float(stats.mannwhitneyu(a, b, alternative="greater").pvalue)
            p_reverse = float(stats.mannwhitneyu(b, a, alternative="greater").pvalue)
        verdict = "yes" if p < 0.05 else ("no, reversed" if p_reverse < 0.05 else "not significant")
        claim = _render(run.config, comp.claim, (comp.better, comp.worse))
        lines.append(f"| {claim} (`{comp.better}` vs `{comp.worse}`) | {shown} | {effect} | {p:.2g} | {verdict} |")
    return lines


def _unfinished(run) -> bool:
    return any(not _complete(res).all() for res in run.results.values())


def summary_markdown(run) -> str:
    cfg = run.config
    lines = [f"# {cfg.name}", ""]
    if cfg.description:
        lines += [_render(cfg, cfg.description).strip(), ""]
    if run.results and _unfinished(run):
        lines += ["**Unfinished run**: it stopped before every repetition finished (see *iterations run*); "
                  "every number below covers only the iterations finished before it stopped.", ""]
    if run.results:
        lines += [
            "Final return = each repetition's average return over the rollouts of the last iteration it finished; "
            "mean, 95% Student-t confidence interval and median over the n repetitions that did not diverge. "
            "*iterations run*: iterations those repetitions finished (\"37 of 100\": the run stopped before the "
            "setting's 100). *diverged*: the search distribution or the returns became NaN/inf, which ended the "
            "repetition (in the iteration given); *worse than start*: of the n, those whose last average return "
            "is below their first; *final mean std*: their mean exploration std after the last iteration.",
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
        lines += ["", "## Figures", "",
                  "Mean over repetitions with its band; on a log (cost) axis the band is drawn as mean ×/÷ "
                  "(1 + half-width / mean), the upper edge mirrored in log space, so it stays above zero cost. "
                  "A setting with diverged repetitions is drawn as its median and interquartile band, each "
                  "diverged repetition counting as the worst from its divergence on.", ""]
        lines += [f"![{p.stem}](figures/{p.name})" for p in run.figures if p.suffix == ".png"]
    return "\n".join(lines) + "\n"


def write_report(run, progress=None) -> None:
    """Write every figure of the config (or one with all settings) and summary.md.

    ``progress(done, total, name)``, if given, is called with done=0 before drawing and after
    each figure's files and summary.md are written.
    """
    figures = run.config.figures or ((default_figure(run.config),) if run.results else ())
    overview = len(figures) > 1
    total = len(figures) + overview + 1
    tell = progress or (lambda done, total, name: None)
    tell(0, total, figures[0].name if figures else "summary.md")  # what is being drawn now
    run.figures = []
    for done, figure in enumerate(figures, start=1):
        run.figures += plot_figure(run, figure)
        tell(done, total, figure.name)
    if overview:
        run.figures += plot_overview(run, figures)
        tell(total - 1, total, "overview")
    atomic_write(run.summary_path, summary_markdown(run).encode())
    tell(total, total, "summary.md")
