"""summary.md and figures of report.py, on small synthetic runs (no optimizer runs)."""

import io
import subprocess
import sys

import numpy as np
import pytest

from policysearch.experiments import ExperimentConfig, RunResult, Setting, SettingResult
from policysearch.experiments import figures as figures_module
from policysearch.experiments import report
from policysearch.experiments.config import Figure
from policysearch.experiments.log_ticks import plain_tick_text


def result(mean_return, diverged_at=None, batch=10, **setting) -> SettingResult:
    """A setting's metrics from its (R, I) average returns; NaN marks iterations not run."""
    mean_return = np.asarray(mean_return, dtype=float)
    reps, width = mean_return.shape
    options = {"key": "s", "initial_std": 5.0, "iterations": width, "repetitions": reps, **setting}
    episodes = np.where(np.isnan(mean_return), np.nan, batch * np.arange(1.0, width + 1))
    std = np.where(np.isnan(mean_return), np.nan, 1.0)
    diverged = np.full(reps, -1) if diverged_at is None else np.asarray(diverged_at)
    return SettingResult(Setting(**options), episodes, mean_return, mean_return, std, diverged)


def pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def make_run(tmp_path, *results, figures=(), **config) -> RunResult:
    cfg = ExperimentConfig(name="t", settings=tuple(r.setting for r in results), figures=tuple(figures),
                           on_divergence="stop", **config)
    (tmp_path / "figures").mkdir(exist_ok=True)
    return RunResult(tmp_path, cfg, {r.setting.key: r for r in results})


def row(summary: str, key: str) -> list[str]:
    line = next(line for line in summary.splitlines() if line.startswith(f"| `{key}` |"))
    return [cell.strip() for cell in line.strip("|").split("|")]


def header(summary: str) -> list[str]:
    line = next(line for line in summary.splitlines() if line.startswith("| setting | label |"))
    return [cell.strip() for cell in line.strip("|").split("|")]


def cell(summary: str, key: str, column: str) -> str:
    names = header(summary)
    index = next(i for i, name in enumerate(names) if name.startswith(column))
    return row(summary, key)[index]


def exploding(reps: int, width: int, rate: float = 10.0) -> np.ndarray:
    """Costs growing by ``rate`` per iteration from the ball throw's 2.1e5 (returns are -cost)."""
    return -2.1e5 * rate ** np.arange(width)[None, :] * np.linspace(1.0, 2.0, reps)[:, None]


@pytest.fixture
def drawn(monkeypatch):
    """Figures that report.py saves, kept open and laid out instead of written and closed."""
    figures = []

    def keep(fig, name, formats):
        buffer = io.BytesIO()
        fig.savefig(buffer, format="png")  # laid out, and a PNG for the overview's tiles
        figures.append(fig)
        return {f"{name}.png": buffer.getvalue()}

    monkeypatch.setattr(figures_module, "_save", keep)
    yield figures
    for fig in figures:
        pyplot().close(fig)


def axes_of(run, figure: Figure):
    fig, ax = pyplot().subplots(layout="constrained")
    figures_module.draw_curves(ax, run, figure)
    fig.canvas.draw()
    return ax


# ---- summary.md ----------------------------------------------------------------------------------
def test_final_return_columns_cover_only_repetitions_that_did_not_diverge(tmp_path):
    # every repetition diverged; the longest-running one has a finite (huge) last average return
    values = exploding(3, 5)
    values[1, 3:] = values[2, 4:] = np.nan
    all_diverged = result(values, diverged_at=[5, 3, 4], key="all")
    # one of four diverged; of the other three, one ends worse than it started
    some = np.array([[-100.0, -50, -10], [-100, -60, -20], [-100, -80, -150], [-100, -1e9, np.nan]])
    some_diverged = result(some, diverged_at=[-1, -1, -1, 2], key="some")
    text = report.summary_markdown(make_run(tmp_path, all_diverged, some_diverged))

    assert cell(text, "all", "final return") == "n/a (all diverged)"
    for column in ("median", "final mean std", "worse than start"):
        assert cell(text, "all", column) == "n/a"
    assert cell(text, "all", "iterations run") == "n/a (all diverged)"
    assert cell(text, "all", "diverged") == "3/3 (in iteration 4-6)"

    assert cell(text, "some", "diverged") == "1/4 (in iteration 3)"
    assert cell(text, "some", "worse than start") == "1/3"
    finals = np.array([-10.0, -20.0, -150.0])
    mean, half = cell(text, "some", "final return").removesuffix(" (n=3)").split(" ± ")
    assert float(mean) == pytest.approx(finals.mean(), rel=1e-3)
    assert float(cell(text, "some", "median")) == -20.0
    assert cell(text, "some", "iterations run") == "3"
    assert "over the n repetitions that did not diverge" in text


def test_partial_run_states_the_iterations_run(tmp_path):
    # a run stopped in iteration 37 of 100: one repetition is one iteration behind, NaN-filled
    values = np.tile(-1000.0 + 10 * np.arange(37.0), (3, 1))
    values[2, 36] = np.nan
    stopped = result(values, key="stopped", iterations=100)
    untouched = result(np.full((2, 1), np.nan), key="untouched", iterations=100)
    budget = result(values[:2], key="budget", iterations=100_000, episodes=5000)
    run = make_run(tmp_path, stopped, untouched, budget, figures=[Figure("f", "f", ("stopped", "untouched", "budget"))])
    report.write_report(run)
    text = run.summary_path.read_text()

    assert "**Unfinished run**" in text
    assert cell(text, "stopped", "iterations run") == "36-37 of 100"
    # each repetition's last finished iteration, not NaN for the one behind
    assert cell(text, "stopped", "final return").endswith("(n=3)")
    assert float(cell(text, "stopped", "median")) == -640.0
    assert cell(text, "untouched", "iterations run") == "0 of 100"
    assert cell(text, "untouched", "final return") == "n/a (no iteration finished)"
    assert cell(text, "budget", "iterations run") == "37 (370 of 5000 rollouts)"
    assert (tmp_path / "figures" / "f.png").stat().st_size > 0


def test_finished_run_has_no_unfinished_note(tmp_path):
    done = result(np.tile(-np.arange(10.0, 0, -1), (2, 1)))
    text = report.summary_markdown(make_run(tmp_path, done))
    assert "Unfinished" not in text and cell(text, "s", "iterations run") == "10"


# ---- figures -------------------------------------------------------------------------------------
def test_cost_axis_shows_the_start_and_a_diverging_median_never_recovers(tmp_path):
    values = exploding(4, 20, rate=1e10)  # to ~1e195
    values[3, 12:] = np.nan  # diverged in iteration 13: the mean of the other three drops there
    run = make_run(tmp_path, result(values, diverged_at=[-1, -1, -1, 12]))
    ax = axes_of(run, Figure("c", "c", ("s",)))
    bottom, top = np.log10(ax.get_ylim())
    start = np.log10(2.1e5)
    assert (start - bottom) / (top - bottom) > 0.02  # off the bottom edge, not clipped on it
    y = ax.lines[0].get_ydata()
    finite = y[np.isfinite(y)]
    assert finite.size == 20 and np.all(np.diff(finite) >= 0)
    assert "median" in ax.get_legend().get_texts()[0].get_text()


def test_capped_axis_and_a_diverged_median_are_said_on_the_plot(tmp_path):
    bounded = result(-2.1e5 * 0.5 ** np.arange(10.0)[None, :].repeat(3, 0), key="bounded")
    values = -2.1e5 * 10.0 ** np.arange(10.0)[None, :].repeat(3, 0)
    values[:, 6:] = np.nan
    gone = result(values, diverged_at=[6, 6, 6], key="gone")
    run = make_run(tmp_path, bounded, gone)
    ax = axes_of(run, Figure("f", "f", ("bounded", "gone")))
    assert ax.get_ylim()[1] == pytest.approx(1e3 * 2.1e5)
    note = ax.get_legend().get_title().get_text()
    assert "axis capped at 2.1e+08" in note and "median diverged" in note
    ends = [line for line in ax.lines if line.get_marker() == "^"]
    assert len(ends) == 1 and ends[0].get_xdata()[0] == 7  # the median ends with iteration 7


def test_coinciding_std_and_variance_readings_are_both_visible(tmp_path):
    values = -np.linspace(2e5, 1e3, 30)[None, :].repeat(3, 0)
    std = result(values, key="std5")
    var = result(values, key="var5", initial_std=None, initial_variance=5.0)
    ax = axes_of(make_run(tmp_path, std, var), Figure("d", "d", ("std5", "var5")))
    solid, dashed = ax.lines[:2]
    assert (solid.get_linestyle(), dashed.get_linestyle()) == ("-", "--")
    assert dashed.get_zorder() > solid.get_zorder()  # on top: the solid one shows in its gaps


def test_legends_are_outside_the_axes(tmp_path, drawn):
    values = -np.linspace(2e5, 10, 40)[None, :].repeat(3, 0)
    settings = [result(values * (1 + 0.01 * i), key=f"s{i}", label=f"a long legend label number {i} " * 2) for i in range(6)]
    figures = [Figure("a", "a", tuple(f"s{i}" for i in range(6))), Figure("b", "b", ("s0", "s1"))]
    run = make_run(tmp_path, *settings, figures=figures)
    report.write_report(run, workers=1)  # drawn here, where the fixture sees the figures
    assert len(drawn) == 2  # a and b; the overview is tiled from their pictures
    for fig in drawn:
        for ax in fig.axes:
            if not ax.get_visible() or ax.get_legend() is None:
                continue
            legend, box = ax.get_legend().get_window_extent(), ax.get_window_extent()
            assert legend.y1 <= box.y0 + 1e-6  # below the data area
            assert legend.x0 >= 0 and legend.y0 >= 0  # and on the figure


def test_log_bands_stay_inside_the_axis_and_noisy_curves_lie_below(tmp_path):
    rng = np.random.default_rng(0)
    # a wide spread: the mean's CI reaches below zero cost in most iterations
    spread = -np.array([1.0, 1.0, 1.0, 1e3])[:, None] * np.linspace(10, 1, 50)[None, :]
    wide = result(spread, key="wide")
    # dense and noisy (one rollout per iteration), and smooth
    noisy = result(-10 ** rng.uniform(0.5, 1.5, size=(3, 2000)), key="noisy", batch=1)
    smooth = result(-np.linspace(1e3, 2, 2000)[None, :].repeat(3, 0), key="smooth", batch=1)
    run = make_run(tmp_path, wide, noisy, smooth)

    ax = axes_of(run, Figure("w", "w", ("wide",)))
    bottom = ax.get_ylim()[0]
    (band,) = ax.collections
    vertices = np.concatenate([p.vertices for p in band.get_paths()])
    assert np.all(np.isfinite(vertices)) and vertices[:, 1].min() >= bottom
    assert set(range(1, 51)) <= set(vertices[:, 0].round().astype(int))  # drawn at every iteration

    ax = axes_of(run, Figure("o", "o", ("noisy", "smooth"), x="episodes"))
    noisy_line, smooth_line = ax.lines[:2]
    assert noisy_line.get_zorder() < smooth_line.get_zorder()
    assert noisy_line.get_linewidth() < smooth_line.get_linewidth()


@pytest.mark.parametrize("label, text", [
    (r"$\mathdefault{10^{-3}}$", "10⁻³"), (r"$\mathdefault{10^{12}}$", "10¹²"), (r"$\mathdefault{2\times10^{1}}$", "2×10¹"),
    (r"$\mathdefault{-5\times10^{-2}}$", "−5×10⁻²"), (r"$\mathdefault{0}$", "0"), ("", ""), (r"$x^2$", r"$x^2$")])
def test_log_tick_labels_are_plain_text(label, text):
    assert plain_tick_text(label) == text


def test_a_log_axis_labels_its_decades_without_mathtext_and_thins_minor_ticks_over_many(tmp_path):
    narrow = result(-np.geomspace(300.0, 30.0, 20)[None, :].repeat(2, 0), key="narrow")  # one decade
    wide = result(-np.geomspace(1e7, 10.0, 20)[None, :].repeat(2, 0), key="wide")  # six decades
    run = make_run(tmp_path, narrow, wide)
    ax = axes_of(run, Figure("n", "n", ("narrow",)))
    minor = [t.get_text() for t in ax.yaxis.get_minorticklabels() if t.get_text()]
    assert minor and "2×10²" in minor and not any("$" in t for t in minor)  # 20, 30, ..., 300 labelled
    ax = axes_of(run, Figure("w", "w", ("wide",)))
    major = [t.get_text() for t in ax.get_yticklabels()]
    assert "10⁴" in major and not any("$" in t for t in major)
    low, high = ax.get_ylim()
    minor_ticks = [v for v in ax.yaxis.get_minorticklocs() if low <= v <= high]
    leading = {round(v / 10 ** np.floor(np.log10(v) + 1e-9)) for v in minor_ticks}
    assert leading == {2, 5}  # not 2, 3, ..., 9 in every decade


def test_default_figure_names_task_optimizer_and_options(tmp_path):
    values = -np.linspace(2e5, 1e3, 5)[None, :].repeat(2, 0)
    res = result(values, key="run", optimizer_options={"learning_rate": 0.4, "baseline": "mean"})
    run = make_run(tmp_path, res)
    figure = figures_module.default_figure(run.config)
    assert figure.title == "ball-throw: policy-gradient (learning rate 0.4, baseline mean, std 5)"
    assert figure.settings == ("run",)
    ax = axes_of(run, figure)
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["policy-gradient on ball-throw"]


def test_learned_throw_legend_names_the_arm_poses(tmp_path):
    from policysearch.experiments.registry import make_task

    res = result(-np.linspace(2e5, 1e3, 5)[None, :].repeat(2, 0))
    res.final_means = [np.zeros(make_task("ball-throw", {}).dim)] * 2
    fig, ax = pyplot().subplots()
    figures_module.draw_best_solution(ax, make_run(tmp_path, res))
    texts = [t.get_text() for t in ax.get_legend().get_texts()]
    assert texts[0] == "arm every 10 steps" and "target" in texts
    pyplot().close(fig)


# ---- the module and write_report -----------------------------------------------------------------
def test_importing_the_report_module_does_not_import_matplotlib():
    code = ("import sys, policysearch.experiments.report, policysearch.experiments.figures; "
            "print('matplotlib' in sys.modules, 'scipy.stats' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split() == ["False", "False"]


def test_write_report_calls_progress_per_figure_and_summary(tmp_path):
    values = -np.linspace(2e5, 1e3, 5)[None, :].repeat(2, 0)
    run = make_run(tmp_path, result(values, key="x"), result(values, key="y"),
                   figures=[Figure("a", "a", ("x",)), Figure("b", "b", ("x", "y"))])
    calls = []
    report.write_report(run, progress=lambda done, total, name: calls.append((done, total, name)))
    assert calls == [(0, 4, "a"), (1, 4, "a"), (2, 4, "b"), (3, 4, "overview"), (4, 4, "summary.md")]
    assert (tmp_path / "figures" / "overview.png").exists() and run.summary_path.exists()
    report.write_report(run)  # without a hook, as before
    assert [p.name for p in run.figures if p.suffix == ".png"] == ["a.png", "b.png", "overview.png"]


def test_preset_placeholders_are_filled_in_for_what_ran(tmp_path):
    values = -np.linspace(2e5, 1e3, 4)[None, :].repeat(2, 0)
    res = result(values)
    run = make_run(tmp_path, res, figures=[Figure("f", "after {iterations} iterations", ("s",))],
                   description="{repetitions} repetitions")
    ax = axes_of(run, run.config.figures[0])
    assert ax.get_title() == "after 4 iterations"
    assert "2 repetitions" in report.summary_markdown(run)


def _two_figure_run(tmp_path):
    values = -np.linspace(2e5, 1e3, 6)[None, :].repeat(3, 0)
    return make_run(tmp_path, result(values, key="x"), result(values * 1.1, key="y"),
                    figures=[Figure("a", "a", ("x",)), Figure("b", "b", ("x", "y"))])


def test_figures_drawn_side_by_side_equal_those_drawn_in_turn(tmp_path):
    run = _two_figure_run(tmp_path)
    report.write_report(run, workers=1)
    serial = {p.name: p.read_bytes() for p in run.figures}
    report.write_report(run, workers=2)
    assert {p.name: p.read_bytes() for p in run.figures} == serial
    assert sorted(serial) == ["a.png", "b.png", "overview.png"]


def test_a_local_run_forks_its_report_workers_at_its_start(tmp_path):
    # in a fresh single-threaded process (a user's), the report's workers are the warm pool forked at
    # the run's start, and what they draw (figures, overview, summary.md) is what this process draws
    code = (
        "import sys; import policysearch.experiments.figure_files as ff; made = []; real = ff.WarmPool\n"
        "class Counted(real):\n"
        "    def __init__(self, n): made.append(n); super().__init__(n)\n"
        "ff.WarmPool = Counted\n"
        "from policysearch.experiments import ExperimentConfig, Setting, run\n"
        "setting = Setting(key='pg', task='ball-throw', initial_std=5.0, iterations=3, repetitions=2,"
        " optimizer_options={'n_samples': 10})\n"
        f"run(ExperimentConfig(name='t', settings=(setting,)), {str(tmp_path)!r}, show_progress=False)\n"
        "print(made)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=300).stdout
    assert out.strip().splitlines()[-1] == "[2]"
    (run_dir,) = tmp_path.glob("t-*")
    drawn = {p.name: p.read_bytes() for p in (run_dir / "figures").iterdir()}
    summary = (run_dir / "summary.md").read_text()
    from policysearch.experiments.results import load_run

    again = load_run(run_dir)
    report.write_report(again, workers=1)  # the same figures drawn again, in this process
    assert {p.name: p.read_bytes() for p in again.figures} == drawn and again.summary_path.read_text() == summary


def test_overview_tiles_the_figures_under_a_title(tmp_path):
    from matplotlib import image

    run = _two_figure_run(tmp_path)
    report.write_report(run, workers=1)
    a, b, overview = (image.imread(tmp_path / "figures" / f"{n}.png") for n in ("a", "b", "overview"))
    assert overview.shape[1] == a.shape[1] + b.shape[1]  # two tiles across (no solution picture here)
    top = overview.shape[0] - max(a.shape[0], b.shape[0])  # the title strip
    assert top > 0 and np.any(overview[:top, :, :3] < 0.5)  # with dark text on it
    np.testing.assert_array_equal(overview[top : top + a.shape[0], : a.shape[1], :3], a[:, :, :3])
    np.testing.assert_array_equal(overview[top : top + b.shape[0], a.shape[1] :, :3], b[:, :, :3])


def test_pdf_and_svg_only_on_request(tmp_path):
    run = _two_figure_run(tmp_path)
    report.write_report(run, workers=1)
    assert not list((tmp_path / "figures").glob("*.pdf"))
    report.write_report(run, formats="png, pdf,svg", workers=1)
    names = {p.name for p in (tmp_path / "figures").iterdir()}
    assert {f"{n}.{e}" for n in ("a", "b", "overview") for e in ("png", "pdf", "svg")} <= names
    assert (tmp_path / "figures" / "a.pdf").read_bytes().startswith(b"%PDF")
    with pytest.raises(ValueError, match="figure formats must be some of png, pdf, svg"):
        report.write_report(run, formats="png,jpeg")


def test_a_worker_that_dies_leaves_its_figures_to_the_report(tmp_path, monkeypatch):
    import os

    from policysearch.experiments import figure_files

    parent, render = os.getpid(), figure_files.render_figure

    def dying(*args):  # every forked worker dies; this process draws
        if os.getpid() != parent:
            os._exit(1)
        return render(*args)

    monkeypatch.setattr(figure_files, "render_figure", dying)
    run = _two_figure_run(tmp_path)
    report.write_report(run, workers=2)
    assert [p.name for p in run.figures] == ["a.png", "b.png", "overview.png"]
    assert all(p.stat().st_size > 0 for p in run.figures)
