"""The final-policy test of a run (``ExperimentConfig.final_test``): each repetition's final mean,
and each task's hand-made baselines, scored by a task method; final_test.csv and summary.md's
"Final policies" table with Wilson intervals and Fisher tests of the counts."""

from __future__ import annotations

import numpy as np

from policysearch.experiments.results import iterations_recorded


def final_test_scores(run) -> dict:
    """``{setting key: scores (R,)}`` of the config's ``final_test`` on each repetition's final mean
    (NaN for a repetition that diverged or finished no iteration)."""
    from policysearch.experiments.registry import make_task

    test, out = run.config.final_test, {}
    for key, res in run.results.items():
        scores = np.full(res.setting.repetitions, np.nan)
        counts = iterations_recorded(res)
        usable = [r for r in range(len(scores)) if counts[r] > 0 and res.diverged_at[r] < 0 and r < len(res.final_means)
                  and np.all(np.isfinite(np.asarray(res.final_means[r], dtype=float)))]
        if usable:
            task = make_task(res.setting.task, res.setting.task_options)
            method = getattr(task, test.method, None)
            if not callable(method):
                raise ValueError(f"final_test: task {res.setting.task!r} has no method {test.method!r}")
            means = np.stack([np.asarray(res.final_means[r], dtype=float) for r in usable])
            scores[usable] = np.asarray(method(means), dtype=float).reshape(len(usable))
        out[key] = scores
    return out


def final_test_baselines(run) -> list[tuple[str, str, float]]:
    """``(task, label, score)`` of the final test on each distinct task's ``baselines()`` policies,
    for a config whose ``final_test`` asks for them (a task without ``baselines`` has none)."""
    from policysearch.experiments.registry import make_task

    test, seen, out = run.config.final_test, set(), []
    for res in run.results.values():
        name, options = res.setting.task, res.setting.task_options
        ident = (name, repr(sorted(options.items())))
        if ident in seen:
            continue
        seen.add(ident)
        task = make_task(name, options)
        for label, theta in getattr(task, "baselines", dict)().items():
            score = float(np.asarray(getattr(task, test.method)(np.asarray(theta, dtype=float)[None])).reshape(-1)[0])
            out.append((name, label, score))
    return out


def final_test_csv(scores: dict, baselines=()) -> bytes:
    """``setting,repetition,score`` rows of ``final_test_scores``; then ``baseline:TASK:LABEL,0,score``
    rows of ``final_test_baselines``."""
    rows = ["setting,repetition,score"]
    rows += [f"{key},{rep},{score!r}" for key, values in scores.items() for rep, score in enumerate(values.tolist())]
    rows += [f"\"baseline:{task}:{label}\",0,{score!r}" for task, label, score in baselines]
    return ("\n".join(rows) + "\n").encode()


def final_test_table(run) -> list[str]:
    from scipy import stats as scipy_stats

    from policysearch.experiments.report import _fmt, iterations_to_target  # report imports this module
    from policysearch.experiments.stats import mean_ci, wilson_interval

    test, target = run.config.final_test, run.config.target_return
    label = test.label or test.method
    if isinstance(target, dict):  # each task its own target
        shown_target = "its task's target (" + ", ".join(f"{t}: {_fmt(v)}" for t, v in target.items()) + ")"
        found_head = " reached its task's target in some iteration (of n) |"
    else:
        shown_target = "" if target is None else f"the target {_fmt(target)}"
        found_head = "" if target is None else f" reached {_fmt(target)} in some iteration (of n) |"
    lines = ["", f"## Final policies: {label}", "",
             f"Each repetition's final mean replayed without exploration by the task's `{test.method}` (score in "
             f"final_test.csv); a repetition succeeds (*{label}*) when its score is >= {_fmt(test.threshold)}. "
             "Successes with their Wilson 95% interval; mean score with its 95% Student-t interval"
             + ("" if target is None else f"; and the repetitions in which some iteration's average return reached "
                f"{shown_target} (a solution found, whether or not the final policy kept it)") + ".", "",
             f"| setting | {label} (of n) | 95% interval | mean score ± 95% CI |{found_head} stated in the paper |",
             "|---|---|---|---|---|" + ("---|" if found_head else "")]
    successes = {}
    for key, scores in run.final_test.items():
        have = scores[np.isfinite(scores)]
        k, n = int(np.sum(have >= test.threshold)), int(have.size)
        successes[key] = (k, n)
        low, high = wilson_interval(k, n)
        mean, half, _ = mean_ci(have[:, None]) if n else (np.array([np.nan]), np.array([np.nan]), None)
        found = ""
        if found_head:  # did the learner ever reach the target, kept or not?
            own = run.config.target_for(key)
            if own is None:
                found = " n/a |"
            else:
                reached = np.isfinite(iterations_to_target(run.results[key], own))
                found = f" {int(reached.sum())}/{reached.size} |"
        lines.append(f"| `{key}` | {k}/{n} | {_fmt(low)}-{_fmt(high)} | {_fmt(mean[0])} ± {_fmt(half[0])} |{found} "
                     f"{test.stated.get(key, '')} |")
    for task, name, score in run.final_baselines:  # one fixed policy: its score, no spread
        verdict = "succeeds" if score >= test.threshold else "fails"
        lines.append(f"| baseline on `{task}`: {name} | {verdict} | n/a | {_fmt(score)} |{' n/a |' if found_head else ''} "
                     "(hand-made policy, not learned) |")
    pairs = {}
    for comp in run.config.comparisons:  # one row per pair of settings (a pair may be compared twice)
        if comp.better in successes and comp.worse in successes:
            pairs.setdefault((comp.better, comp.worse), comp)
    pairs = list(pairs.values())
    if pairs:
        lines += ["", "Comparisons of the counts (one-sided Fisher exact test that the first setting succeeds "
                  "more often):", "", f"| claim | {label}: first / second | p | holds |", "|---|---|---|---|"]
        for comp in pairs:
            (ka, na), (kb, nb) = successes[comp.better], successes[comp.worse]
            if na and nb:
                p = float(scipy_stats.fisher_exact([[ka, na - ka], [kb, nb - kb]], alternative="greater").pvalue)
                verdict = "yes" if p < 0.05 else "not significant"
            else:
                p, verdict = float("nan"), "n/a"
            claim = run.config.render(comp.claim, (comp.better, comp.worse))
            lines.append(f"| {claim} | {ka}/{na} / {kb}/{nb} | {p:.2g} | {verdict} |")
    return lines
