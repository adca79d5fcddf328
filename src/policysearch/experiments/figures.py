"""Figures of a run: learning curves with their bands (or medians, where repetitions diverged),
one per configured figure plus an overview, and a task's own drawing of a learned solution.

matplotlib is imported by the functions that draw: the CLI imports the report modules, and
``policysearch --help`` must not pay for it.
"""

from __future__ import annotations

import io
import warnings

import numpy as np

from policysearch.experiments.config import Figure
from policysearch.experiments.log_ticks import plain_log_labels
from policysearch.experiments.results import best_setting, final_returns, returns_with_divergence

_PLT = None
LEGEND_GAP_PT = 34  # below the axes: clears the x tick labels and the x label
RIGHT_IN = 0.15  # right margin: room for half of the last x tick label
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
            values = returns_with_divergence(res)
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
    the cost ``-return`` on a log scale when every plotted value is negative (unless the figure
    asks for ``yscale = "linear"``).
    """
    results = [run.results[key] for key in figure.settings]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        log = figure.yscale == "auto" and all(np.nanmax(r.mean_return) < 0 for r in results
                                              if np.isfinite(r.mean_return).any())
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
        plain_log_labels(ax)
        ax.set_ylabel("cost = -average return (log scale)")
    else:
        ax.set_ylabel(figure.ylabel or "average return")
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
    ax.set_title(run.config.render(figure.title, figure.settings), fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    _legend_below(ax, handles, labels, legend_size, notes)


def _episode_axis(res) -> np.ndarray:
    """Rollouts used after each iteration (equal across repetitions for a fixed batch size)."""
    with np.errstate(invalid="ignore"):
        return np.nanmax(np.where(np.isfinite(res.episodes), res.episodes, -np.inf), axis=0)


def _legend_rows(figure: Figure) -> int:
    return len(figure.settings) + 2  # room for the notes a figure may add


FORMATS = ("png", "pdf", "svg")  # what a report can write; PNG alone unless asked (--formats)
DPI = 120


def check_formats(formats) -> tuple[str, ...]:
    """``formats`` (``"png,pdf"`` or a sequence) as a tuple of file types, PNG first: the overview
    is tiled from the PNGs, so they are always drawn."""
    items = [formats] if isinstance(formats, str) else list(formats)
    names = [part.strip().lower().lstrip(".") for item in items for part in str(item).split(",") if part.strip()]
    unknown = [f for f in names if f not in FORMATS]
    if unknown or not names:
        raise ValueError(f"figure formats must be some of {', '.join(FORMATS)}, comma-separated (e.g. png,pdf); "
                         f"got {formats!r}")
    return ("png",) + tuple(dict.fromkeys(f for f in names if f != "png"))


def _save(fig, name: str, formats: tuple[str, ...]) -> dict[str, bytes]:
    """The figure's files ``{name.ext: contents}``, one render per format; closes the figure."""
    files = {}
    for ext in formats:
        buffer = io.BytesIO()
        fig.savefig(buffer, format=ext, dpi=DPI)
        files[f"{name}.{ext}"] = buffer.getvalue()
    _pyplot().close(fig)
    return files


def render_figure(run, figure: Figure, formats: tuple[str, ...] = ("png",)) -> tuple[dict[str, bytes], list]:
    """One figure of the config: its files ``{name.ext: contents}`` (PNG first) and, for a trace
    figure, its legend lines (the summary lists them). Touches no file, so a worker process of
    any backend can draw it."""
    notes: list = []
    fig, ax = _pyplot().subplots(figsize=(7, 4.2 + 0.14 * _legend_rows(figure)))
    fig.subplots_adjust(left=0.1, right=1 - RIGHT_IN / 7)  # the legend's column test measures this width
    draw(ax, run, figure, notes=notes if figure.kind == "trace" else None)
    _fit(fig, ax)
    return _save(fig, figure.name, formats), notes


def _fit(fig, ax) -> None:
    """Margins for one axes with a title above and the legend below, from the widths of the
    major y tick labels and the legend's height: one measuring pass, where constrained layout
    made two of every tick label's extent (~60% of a figure's time)."""
    renderer = fig.canvas.get_renderer()
    width, height = fig.get_size_inches()
    inches = 1.0 / fig.dpi
    labels = [t.get_window_extent(renderer).width for t in ax.yaxis.get_majorticklabels() if t.get_text()]
    ylabel = ax.yaxis.label.get_window_extent(renderer).width if ax.yaxis.label.get_text() else 0.0
    left = (max(labels, default=0.0) + ylabel) * inches + 0.22  # + tick marks, pads and the edge
    title = ax.title.get_window_extent(renderer).height * inches if ax.title.get_text() else 0.0
    legend = ax.get_legend()
    below = legend.get_window_extent(renderer).height * inches if legend is not None else 0.0
    bottom = LEGEND_GAP_PT / 72 + below + 0.06
    fig.subplots_adjust(left=min(left / width, 0.4), right=1 - RIGHT_IN / width, top=1 - (title + 0.12) / height,
                        bottom=min(bottom / height, 0.7))


def render_solution(run) -> bytes | None:
    """PNG of the task's drawing of the best setting's learned solution (``draw_best_solution``),
    the overview's spare panel; None when the task draws none."""
    fig, ax = _pyplot().subplots(figsize=(7, 5), layout="constrained")
    draw_best_solution(ax, run)
    if not ax.get_visible():
        _pyplot().close(fig)
        return None
    return _save(fig, "solution", ("png",))["solution.png"]


def draw(ax, run, figure: Figure, legend_size: float = 8, notes: list | None = None) -> None:
    if figure.kind == "trace":
        draw_traces(ax, run, figure, legend_size, notes)
    else:
        draw_curves(ax, run, figure, legend_size)


def draw_traces(ax, run, figure: Figure, legend_size: float = 8, notes: list | None = None) -> None:
    """``task.trace(theta) -> (time, values, ylabel, note)`` of the final mean of each setting's
    repetition with the best final return (settings whose task has no ``trace`` are left out)."""
    from policysearch.experiments.registry import make_task

    handles, labels, ylabel = [], [], ""
    settings = [run.results[key].setting for key in figure.settings]
    for key in figure.settings:
        res = run.results[key]
        final = final_returns(res)
        if not res.final_means or not np.isfinite(final).any():
            continue
        best = int(np.nanargmax(final))
        trace = getattr(make_task(res.setting.task, res.setting.task_options), "trace", None)
        if trace is None:
            continue
        time, values, ylabel, note = trace(np.asarray(res.final_means[best], dtype=float))
        (line,) = ax.plot(time, values, lw=0.8)
        handles.append(line)
        labels.append(f"{_label(res.setting, settings)}, repetition {best}: {note}")
        if notes is not None:
            notes.append(f"`{key}`, repetition {best} (best final return): {note}")
    ax.set_xlabel("time (s)")
    ax.set_ylabel(ylabel)
    ax.set_title(run.config.render(figure.title, figure.settings), fontsize=10)
    ax.grid(True, alpha=0.3)
    _legend_below(ax, handles, labels, legend_size)


def draw_best_solution(ax, run) -> None:
    """The task's own drawing (``task.draw_solution(ax, theta)``, if it offers one) of repetition 0's
    final mean in the setting with the best median final return; the panel stays empty otherwise."""
    from policysearch.experiments.registry import make_task

    best = run.results[best_setting(run)]
    task = make_task(best.setting.task, best.setting.task_options)
    draw = getattr(task, "draw_solution", None)  # a task may offer a picture of a solution
    if draw is None or not best.final_means:
        ax.set_visible(False)
        return
    draw(ax, best.final_means[0], title=f"learned: {_label(best.setting)}")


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
