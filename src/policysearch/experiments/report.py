"""summary.md of a run, finished or stopped part-way (NaN-filled repetitions), and
``write_report``, which draws the figures (``figures.py``) and writes it.

scipy is imported by the functions that test claims: the CLI imports this module, and
``policysearch --help`` must not pay for it.
"""

from __future__ import annotations

import warnings

import numpy as np

from policysearch.experiments.figure_files import OVERVIEW, SUMMARY, VIDEO, draw_all, draw_items
from policysearch.experiments.figures import check_formats, default_figure
from policysearch.experiments.final_test import final_test_baselines, final_test_csv, final_test_scores, final_test_table
from policysearch.experiments.results import (
    final_or_worst,
    final_returns,
    finished_repetitions,
    iterations_recorded,
    last_value,
    stop_lines,
)
from policysearch.experiments.rundir import atomic_write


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
    s, counts = res.setting, iterations_recorded(res)
    if not ok.any():
        return "n/a (all diverged)"
    text = _span(counts[ok])
    if finished_repetitions(res)[ok].all():
        return text
    if s.episodes is None:
        return f"{text} of {s.iterations}"
    used = np.nan_to_num(last_value(res.episodes, counts)[ok])
    return f"{text} ({_span(used)} of {s.episodes} rollouts)"


def _diverged(res) -> str:
    text = f"{res.n_diverged}/{res.setting.repetitions}"
    if res.n_diverged:  # 1-based, as the figures: the iteration whose update failed
        text += f" (in iteration {_span(res.diverged_at[res.diverged_at >= 0] + 1)})"
    return text


def _settings_table(run) -> list[str]:
    from policysearch.experiments.stats import mean_ci

    per_task = isinstance(run.config.target_return, dict)  # each setting reaches for its task's target
    any_target = any(run.config.target_for(key) is not None for key in run.results)
    head = ("| setting | label | initial std | iterations run | diverged | worse than start (of n) | "
            "final return: mean ± 95% CI (n) | median | final mean std |")
    if per_task and any_target:
        head += " target (its task's) | iterations to reach it: median [range] | rollouts to reach it |"
    elif any_target:
        target = run.config.target_return
        head += f" iterations to reach {_fmt(target)}: median [range] | rollouts to reach {_fmt(target)} |"
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for key, res in run.results.items():
        s = res.setting
        counts = iterations_recorded(res)
        ok = res.diverged_at < 0
        finals = final_returns(res)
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
            std_final = np.nanmean(last_value(res.mean_std, counts)[have])
            cells = [f"{worse}/{n}", f"{_fmt(mean[0])} ± {_fmt(half[0])} (n={n})", _fmt(np.median(finals[have])),
                     _fmt(std_final)]
        else:
            why = "n/a (all diverged)" if not ok.any() else "n/a (no iteration finished)"
            cells = ["n/a", why, "n/a", "n/a"]
        row = f"| `{key}` | {s.display_label} | {reading} | {_iterations_run(res, ok)} | {_diverged(res)} | " + " | ".join(cells) + " |"
        target = run.config.target_for(key)
        if per_task and any_target:
            row += f" {'n/a' if target is None else _fmt(target)} |"
        if target is not None:
            limit = int(np.nanmax(res.episodes)) if np.isfinite(res.episodes).any() else 0
            row += (
                f" {_fmt_iterations(iterations_to_target(res, target), res.mean_return.shape[1])} |"
                f" {_fmt_iterations(episodes_to_target(res, target), limit)} |"
            )
        elif any_target:
            row += " n/a | n/a |"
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


def _threshold_text(value) -> str:
    """A success threshold, or a table of them by task."""
    if isinstance(value, dict):
        return "its task's: " + ", ".join(f"{task} {_fmt(v)}" for task, v in value.items())
    return _fmt(value)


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
        "| setting | " + " | ".join(f"{n} (return >= {_threshold_text(cfg.success[n])})" for n in names) + " |",
        "|---|" + "---|" * len(names),
    ]
    for key, res in run.results.items():
        cells = []
        for name in names:
            threshold = cfg.success_threshold(name, key)
            if threshold is None:
                cells.append("n/a")
                continue
            reached = episodes_to_success(res, threshold, cfg.success_window)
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
            a, b = final_or_worst(better), final_or_worst(worse)  # higher is better
            shown = f"final return, median: {_fmt(np.median(a))} / {_fmt(np.median(b))}"
            ma, mb = np.median(a), np.median(b)
            diff, half = welch_difference(a, b)
            if np.isfinite(ma) and np.isfinite(mb) and ma < 0 and mb < 0:
                effect = f"cost ratio {_fmt(mb / ma)}x; mean difference {_fmt(diff)} ± {_fmt(half)}"
            elif np.all(np.isfinite(a)) and np.all(np.isfinite(b)):
                effect = f"mean difference {_fmt(diff)} ± {_fmt(half)}"
            else:
                effect = f"diverged: {better.n_diverged} / {worse.n_diverged} of {len(a)} repetitions"
        else:
            if comp.metric == "success":  # running mean of success_window rollouts
                name = next(iter(run.config.success))
                ta, tb = (run.config.success_threshold(name, k) for k in (comp.better, comp.worse))
                window = run.config.success_window
                ia, ib = episodes_to_success(better, ta, window), episodes_to_success(worse, tb, window)
            else:
                ta, tb = run.config.target_for(comp.better), run.config.target_for(comp.worse)
                ia, ib = episodes_to_target(better, ta), episodes_to_target(worse, tb)
            a, b = -ia, -ib  # fewer rollouts is better
            reach = _fmt(ta) if ta == tb else f"{_fmt(ta)} / {_fmt(tb)}"
            if comp.metric == "success":
                reach = f"a running mean of {run.config.success_window} at {reach}"
            shown = f"rollouts to {reach}, median: {_fmt(np.median(ia))} / {_fmt(np.median(ib))}".replace("n/a", "never")
            if np.isfinite(np.median(ia)) and np.isfinite(np.median(ib)):
                effect = f"{_fmt(np.median(ib) / np.median(ia))}x fewer rollouts"
            else:
                effect = f"reached the target in {int(np.isfinite(ia).sum())} / {int(np.isfinite(ib).sum())} of {len(ia)} repetitions"
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # all-tied samples (e.g. both never reach the target)
            p = float(stats.mannwhitneyu(a, b, alternative="greater").pvalue)
            p_reverse = float(stats.mannwhitneyu(b, a, alternative="greater").pvalue)
        verdict = "yes" if p < 0.05 else ("no, reversed" if p_reverse < 0.05 else "not significant")
        claim = run.config.render(comp.claim, (comp.better, comp.worse))
        lines.append(f"| {claim} (`{comp.better}` vs `{comp.worse}`) | {shown} | {effect} | {p:.2g} | {verdict} |")
    return lines


def _unfinished(run) -> bool:
    return any(not finished_repetitions(res).all() for res in run.results.values())


def summary_markdown(run) -> str:
    cfg = run.config
    lines = [f"# {cfg.name}", ""]
    if cfg.description:
        lines += [cfg.render(cfg.description).strip(), ""]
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
        lines += stop_lines(run)  # why CMA-ES repetitions ended (results.stop_lines)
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
    if getattr(run, "final_test", None):
        lines += final_test_table(run)
    if run.function_table:
        lines += ["", "## Test functions", "", run.function_table.rstrip()]
    if getattr(run, "task_warnings", None):
        lines += ["", "## Task warnings", "", "Episodes the tasks flagged (counted over the run and its resumes, "
                  "warnings.json):", ""]
        lines += [f"- {kind}: **{count}** episode{'s' if count != 1 else ''}" for kind, count in run.task_warnings.items()]
    for name, notes in (getattr(run, "trace_notes", None) or {}).items():
        title = next(f.title for f in cfg.figures if f.name == name)
        lines += ["", f"## {cfg.render(title)}", "", "The final mean of each setting's best repetition, replayed "
                  f"once (figure `{name}`):", ""] + [f"- {note}" for note in notes]
    if run.figures:
        lines += ["", "## Figures", "",
                  "Mean over repetitions with its band; on a log (cost) axis the band is drawn as mean ×/÷ "
                  "(1 + half-width / mean), the upper edge mirrored in log space, so it stays above zero cost. "
                  "A setting with diverged repetitions is drawn as its median and interquartile band, each "
                  "diverged repetition counting as the worst from its divergence on.", ""]
        lines += [f"![{p.stem}](figures/{p.name})" for p in run.figures if p.suffix == ".png"]
    return "\n".join(lines) + "\n"


def write_report(run, progress=None, formats=("png",), backend=None, workers: int | None = None, pool=None) -> None:
    """Write every figure of the config (or one with all settings), the overview and summary.md.

    ``formats``: file types of each figure (``figures.FORMATS``; PNG always). The figures are drawn
    side by side (``figure_files``): in ``backend``'s workers when it has a pool, in ``pool`` (a
    ``figure_files.warm_pool``) when given, else in up to ``workers`` processes (default: the
    machine's cores; 1 draws in this process). The overview and summary.md are made after them,
    in the same workers. ``progress(done, total, name)``, if given, is called with done=0 before
    drawing and after each figure's files and summary.md are written.
    """
    formats = check_formats(formats)
    figures = run.config.figures or ((default_figure(run.config),) if run.results else ())
    overview = len(figures) > 1
    total = len(figures) + overview + 1
    tell = progress or (lambda done, total, name: None)
    tell(0, total, figures[0].name if figures else "summary.md")  # what is being drawn now
    run.figures, run.trace_notes, run.videos = [], {}, []
    if run.config.final_test is not None and run.results:
        run.final_test = final_test_scores(run)
        run.final_baselines = final_test_baselines(run) if run.config.final_test.baselines else []
        atomic_write(run.run_dir / "final_test.csv", final_test_csv(run.final_test, run.final_baselines))
    folder = run.run_dir / "figures"
    items = draw_items(run, figures, formats, with_solution=overview)
    results: list = [None] * len(items)
    written = 0

    def write(files: dict) -> None:
        for name, data in files.items():
            atomic_write(folder / name, data)
            run.figures.append(folder / name)

    def arrived(i: int, result) -> None:  # files are written in config order, as their figures finish
        nonlocal written
        results[i] = result
        while written < len(figures) and results[written] is not None:
            files, notes = results[written]
            write(files)
            if figures[written].kind == "trace":
                run.trace_notes[figures[written].name] = notes
            written += 1
            tell(written, total, figures[written - 1].name)

    draw_all(items, backend, workers, arrived, pool)
    for item, result in zip(items, results):
        if item[0] == VIDEO:
            name, data = result
            atomic_write(run.run_dir / "videos" / name, data)
            run.videos = [run.run_dir / "videos" / name]
    last = []  # the overview (from the figures' PNGs) and summary.md (which lists it), side by side
    if overview:
        panels = [files[f"{figure.name}.png"] for (files, _), figure in zip(results, figures)]
        last.append((OVERVIEW, run, (figures, panels, results[len(figures)]), formats))
        run.figures += [folder / f"overview.{ext}" for ext in formats]
    last.append((SUMMARY, run, None, formats))
    *made, summary = draw_all(last, backend, workers, pool=pool)
    for files in made:
        for name, data in files.items():
            atomic_write(folder / name, data)
        tell(total - 1, total, "overview")
    atomic_write(run.summary_path, summary.encode())
    tell(total, total, "summary.md")
