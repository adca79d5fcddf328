"""CMA-ES stopping rules (pycma's, [Han16] B.3) and IPOP/BIPOP restarts inside ask/tell
(Auger & Hansen 2005; Hansen 2009); the runner ends a stopped repetition and says why."""

import json
import shutil
from dataclasses import replace

import numpy as np
import pytest

from policysearch.experiments import ExperimentConfig, Setting, load_run, resume, run
from policysearch.experiments.registry import make_optimizer
from policysearch.experiments.runner import check_settings
from policysearch.search.cmaes import CMAES, CMAESConfig


def rastrigin(x):
    return 10.0 * x.shape[1] + np.sum(x**2 - 10.0 * np.cos(2.0 * np.pi * x), axis=1)


def sphere(x):
    return np.sum(x**2, axis=1)


def flat(x):
    return np.ones(x.shape[0])


def drive(opt, f, rng, max_generations, target=None):
    """ask/tell until ``opt.stop()``, a best sample below ``target`` or ``max_generations``; the
    evaluations used, or None where the target was not reached."""
    evals = 0
    for _ in range(max_generations):
        thetas = opt.ask(rng)
        costs = f(thetas)
        evals += thetas.shape[0]
        if target is not None and costs.min() < target:
            return evals
        opt.tell(thetas, -costs)
        if opt.stop():
            return None
    return None


# ---- stopping rules: each fires where it must, none on a healthy run -------------------------------


def test_a_healthy_run_does_not_stop():
    opt = CMAES(np.ones(5), 1.0)
    rng = np.random.default_rng(0)
    for _ in range(60):  # sphere from f = 5 to about 1e-6: every rule's condition is far away
        thetas = opt.ask(rng)
        opt.tell(thetas, -sphere(thetas))
        assert opt.stop() == {}
    assert sphere(opt.mean[None])[0] < 1e-3


def test_tolfun_stops_flat_returns_after_one_generation():
    opt = CMAES(np.zeros(4), 1.0)
    assert drive(opt, flat, np.random.default_rng(1), 50) is None
    assert opt.iteration == 1 and opt.stop() == {"tolfun": 1e-11}


def test_tolfunhist_needs_ten_generations_of_history():
    opt = CMAES(np.zeros(4), 1.0, tolfun=0.0)
    drive(opt, flat, np.random.default_rng(1), 50)
    assert opt.iteration == 10 and list(opt.stop()) == ["tolfunhist"]


def test_no_rule_at_all_with_stop_rules_false():
    opt = CMAES(np.zeros(4), 1.0, stop_rules=False)
    drive(opt, flat, np.random.default_rng(1), 30)
    assert opt.iteration == 30 and opt.stop() == {}


def test_tolx_stops_once_every_std_is_below_1e_minus_11_of_sigma0():
    opt = CMAES(np.ones(3), 2.0, tolfun=0.0, tolfunhist=0.0)
    drive(opt, sphere, np.random.default_rng(2), 2000)
    assert "tolx" in opt.stop(), opt.stop()
    assert np.all(opt.std < 2e-11) and np.all(np.abs(opt.sigma * opt.p_c) < 2e-11)
    # one generation earlier it did not hold: the rule fired at the first generation it could
    assert opt.iteration < 2000


def test_tolconditioncov_stops_an_ill_conditioned_covariance():
    state = CMAES(np.ones(3), 1.0, eigen_interval=1).state_dict()
    state["C"] = np.diag([1.0, 1.0, 1e15])
    state["B"], state["D"] = np.eye(3), np.sqrt([1.0, 1.0, 1e15])
    state["D"] = np.sort(state["D"])
    opt = CMAES.from_state_dict(state)
    rng = np.random.default_rng(3)
    thetas = opt.ask(rng)
    opt.tell(thetas, -sphere(thetas))
    assert "tolconditioncov" in opt.stop()
    assert opt.D[-1] / opt.D[0] > 1e7  # sqrt(1e14)


def test_noeffectcoord_names_the_coordinate_a_step_cannot_move():
    # m_0 = 1e20: 0.2 sigma sqrt(C_00) ~ 0.2 is far below half its ulp (8192); the others move
    opt = CMAES(np.array([1e20, 0.0, 0.0]), 1.0)
    noise = np.random.default_rng(9)
    drive(opt, lambda x: noise.random(x.shape[0]), np.random.default_rng(4), 1)
    assert opt.stop()["noeffectcoord"] == [0]  # (the principal axis along e_0, if tested, has no effect either)
    assert set(opt.stop()) <= {"noeffectcoord", "noeffectaxis"}


def test_noeffectaxis_fires_for_a_principal_axis_that_leaves_the_mean_unchanged():
    # a 45-degree axis with a tiny eigenvalue at m = (1e10, 1e10): moving along it changes nothing
    # (0.1 sigma D_0 ~ 1e-9 < half the ulp of 1e10), while each coordinate alone still moves
    q = np.array([[1.0, 1.0], [-1.0, 1.0]]) / np.sqrt(2.0)
    # (its condition number, ~1/eps after the eigenvalue floor, would also fire tolconditioncov: off here)
    state = CMAES(np.full(2, 1e10), 1.0, eigen_interval=1, tolconditioncov=0.0).state_dict()
    state["C"] = q @ np.diag([1e-30, 1.0]) @ q.T
    state["B"], state["D"] = q, np.array([1e-15, 1.0])
    state["iteration"] = 1  # after the next tell: generation 2, axis 2 mod 2 = 0 is tested
    opt = CMAES.from_state_dict(state)
    noise = np.random.default_rng(5)
    thetas = opt.ask(np.random.default_rng(6))
    opt.tell(thetas, noise.random(thetas.shape[0]))
    assert opt.stop() == {"noeffectaxis": 0}


def test_tolstagnation_stops_a_search_on_pure_noise_but_not_before_its_window():
    opt = CMAES(np.zeros(2), 1.0, tolfun=0.0, tolfunhist=0.0, tolconditioncov=0.0, noeffect=False)
    noise = np.random.default_rng(7)
    drive(opt, lambda x: noise.random(x.shape[0]), np.random.default_rng(8), 3000)
    assert list(opt.stop()) == ["tolstagnation"]
    assert opt.stagnation_generations == int(100 + 100 * 2**1.5 / 6)
    assert 500 < opt.iteration < 3000  # over 100 samples of every 5th generation are needed


def test_max_evaluations_stops_at_the_first_generation_that_reaches_it():
    opt = CMAES(np.ones(4), 1.0, max_evaluations=50)  # lambda = 8
    drive(opt, sphere, np.random.default_rng(0), 100)
    assert opt.stop() == {"maxfevals": 56} and opt.evaluations == 56


# ---- restarts ---------------------------------------------------------------------------------------


def test_ipop_solves_rastrigin_where_the_single_run_stops_in_a_local_minimum():
    # d = 10 from x0 = 3, sigma0 = 2 (the acceptance case), seed 1: one run stops by tolfun at f ~ 10
    start = np.full(10, 3.0)
    single = CMAES(start, 2.0)
    assert drive(single, rastrigin, np.random.default_rng(1), 5000, target=1e-8) is None
    assert "tolfun" in single.stop() and rastrigin(single.mean[None])[0] > 1.0
    ipop = CMAES(start, 2.0, restarts="ipop")
    evals = drive(ipop, rastrigin, np.random.default_rng(1), 5000, target=1e-8)
    assert evals is not None and evals < 200_000
    assert len(ipop.runs) >= 1 and ipop.population_size == 10 * 2 ** len(ipop.runs)


def test_ipop_population_doubles_at_each_restart_until_max_restarts():
    opt = CMAES(np.zeros(10), 1.0, restarts="ipop", max_restarts=5)  # flat: every run ends after one generation
    drive(opt, flat, np.random.default_rng(0), 100)
    assert [r["population_size"] for r in opt.runs] == [10, 20, 40, 80, 160]  # lambda_k = lambda0 2^k
    assert opt.population_size == 320 and opt.stop() == {"tolfun": 1e-11}
    assert opt.evaluations == 10 * (2**6 - 1)


def test_bipop_interlaces_doubling_large_runs_with_small_local_runs():
    opt = CMAES(np.zeros(10), 2.0, restarts="bipop", max_restarts=4)
    rng, sigmas = np.random.default_rng(0), []
    while not opt.stop():
        thetas = opt.ask(rng)
        sigmas.append((opt.population_size, opt.sigma, opt._bipop["regime"]))
        opt.tell(thetas, -flat(thetas))
    runs = opt.runs + [{"population_size": opt.population_size, "regime": opt._bipop["regime"],
                        "evaluations": opt.run_evaluations}]
    large = [r["population_size"] for r in runs if r["regime"] == "large"]
    assert large == [20, 40, 80, 160]  # 10 * 2^k, k = 1..max_restarts: small runs do not count
    small_evals, large_evals = 0, 0
    for k, r in enumerate(runs):
        if k:  # the regime follows the evaluations each used so far (the first run counts as small)
            assert r["regime"] == ("small" if small_evals < max(1, large_evals) else "large")
        if r["regime"] == "small":
            small_evals += r["evaluations"]
        else:
            large_evals += r["evaluations"]
    n_large = 0
    for lam, sigma, regime in sigmas[1:]:
        if regime == "small":  # lambda0 (2^k)^(U^2) after k large runs, sigma0 10^(-2 U)
            assert 10 <= lam <= 10 * 2**n_large and 0.02 <= sigma <= 2.0
        else:
            n_large += 1
            assert sigma == 2.0
    assert any(r["regime"] == "small" for r in runs[1:])


def _continue(opt, rng, generations):
    """Samples of the next ``generations`` generations on Rastrigin, and the state after them."""
    samples = []
    for _ in range(generations):
        thetas = opt.ask(rng)
        samples.append(thetas)
        opt.tell(thetas, -rastrigin(thetas))
    return samples, json.dumps(opt.state_dict(), default=lambda a: a.tolist())


@pytest.mark.parametrize("strategy", ["ipop", "bipop"])
def test_state_dict_mid_restart_continues_bit_for_bit(strategy):
    """Saved (through JSON, as the journal does) with a restart pending and in the middle of a
    later run; the restored optimizer and generator give the very samples and state the original does."""
    opt = CMAES(np.full(5, 3.0), 2.0, restarts=strategy, restart_box=(-4.0, 4.0))
    rng = np.random.default_rng(11)
    checked = set()
    for _ in range(5000):
        moment = "pending" if opt._restart_pending else "mid-run" if opt.runs and opt.iteration == 7 else None
        if moment and moment not in checked:
            saved, saved_rng = json.loads(json.dumps(opt.state_dict(), default=lambda a: a.tolist())), rng.bit_generator.state
            twin, twin_rng = CMAES.from_state_dict(saved), np.random.default_rng()
            twin_rng.bit_generator.state = saved_rng
            ours, theirs = _continue(opt, rng, 40), _continue(twin, twin_rng, 40)
            assert len(ours[0]) == len(theirs[0])
            for a, b in zip(ours[0], theirs[0]):
                np.testing.assert_array_equal(a, b)
            assert ours[1] == theirs[1]
            checked.add(moment)
            if len(checked) == 2:
                break
            continue
        thetas = opt.ask(rng)
        opt.tell(thetas, -rastrigin(thetas))
    assert checked == {"pending", "mid-run"}
    assert opt.runs


def test_restarts_from_the_box_draw_the_start_from_the_ask_rng():
    opt = CMAES(np.zeros(3), 1.0, restarts="ipop", restart_box=[-5, 5])
    drive(opt, flat, np.random.default_rng(0), 1)  # one generation: tolfun, restart pending
    assert opt.stop() == {} and opt._restart_pending
    rng = np.random.default_rng(42)
    opt.ask(rng)
    expected = np.random.default_rng(42).uniform(-5.0, 5.0, 3)
    np.testing.assert_array_equal(opt.mean, expected)
    assert opt.population_size == 14 and opt.sigma == 1.0


# ---- bad options --------------------------------------------------------------------------------------


@pytest.mark.parametrize("options, words", [
    ({"restarts": "ipopp"}, "restarts must be unset (no restarts), 'ipop' or 'bipop'"),
    ({"restarts": "ipop", "restart_box": [5, 1]}, "restart_box must be unset or [low, high]"),
    ({"restarts": "ipop", "restart_box": 3}, "restart_box must be unset or [low, high]"),
    ({"restart_box": [-1, 1]}, "restart_box needs restarts"),
    ({"restarts": "bipop", "mu": 3}, "mu cannot be combined with restarts"),
    ({"tolfun": -1.0}, "tolfun must be a finite number >= 0"),
    ({"tolx": float("nan")}, "tolx must be a finite number >= 0"),
    ({"tolstagnation": 2.5}, "tolstagnation must be"),
    ({"max_restarts": -1}, "max_restarts must be"),
    ({"max_evaluations": 0}, "max_evaluations must be"),
    ({"stop_rules": "yes"}, "stop_rules must be True or False"),
])
def test_bad_options_name_the_expected_form(options, words):
    with pytest.raises(ValueError) as err:
        CMAESConfig(**options)
    assert words in str(err.value)


def test_a_bad_restarts_option_in_a_setting_names_the_setting():
    config = ExperimentConfig(name="bad", settings=(Setting(key="c", task="sphere", optimizer="cmaes", initial_std=1.0,
                                                            optimizer_options={"restarts": "sometimes"}),))
    with pytest.raises(ValueError, match=r"setting 'c': .*'ipop' or 'bipop', got 'sometimes'"):
        check_settings(config)


def test_the_cli_option_form_reaches_the_config():
    opt = make_optimizer("cmaes", {"restarts": "ipop", "restart_box": [-2.0, 2.0]}, 4, 0.0, 1.0)
    assert opt.config.restarts == "ipop" and opt.config.restart_box == (-2.0, 2.0)


# ---- the runner ------------------------------------------------------------------------------------

SETTINGS = (
    Setting(key="cma", task="rastrigin", task_options={"dim": 5}, optimizer="cmaes", initial_mean=3.0, initial_std=2.0,
            iterations=5000, repetitions=3),
    Setting(key="cma-ipop", task="rastrigin", task_options={"dim": 5}, optimizer="cmaes", initial_mean=3.0,
            initial_std=2.0, iterations=5000, repetitions=2, seed=1,
            optimizer_options={"restarts": "ipop", "max_restarts": 2}),
    Setting(key="xnes", task="rastrigin", task_options={"dim": 5}, optimizer="xnes", initial_mean=3.0, initial_std=2.0,
            iterations=150, repetitions=2),
)


@pytest.fixture(scope="module")
def stopped_run(tmp_path_factory):
    return run(ExperimentConfig(name="stops", settings=SETTINGS), tmp_path_factory.mktemp("stops"), show_progress=False)


def test_the_runner_ends_a_stopped_repetition_and_the_summary_names_the_reason(stopped_run):
    res = stopped_run.results
    cma = res["cma"]
    counts = np.sum(~np.isnan(cma.episodes), axis=1)
    assert np.all(counts < 5000) and cma.stop_reasons == ["tolfun"] * 3
    ipop = res["cma-ipop"]
    per_iteration = np.diff(np.nan_to_num(ipop.episodes[0], nan=np.nan))
    assert {8, 16, 32} <= set(per_iteration[np.isfinite(per_iteration)].astype(int))  # lambda0 = 8, doubled twice
    assert all(r == "tolfun" for r in ipop.stop_reasons)
    assert res["xnes"].stop_reasons is None and res["xnes"].episodes.shape[1] == 150  # no rules: untouched
    summary = stopped_run.summary_path.read_text()
    assert "- `cma` stopped: tolfun 3/3" in summary and "- `cma-ipop` stopped: tolfun 2/2" in summary
    assert "`xnes` stopped" not in summary and "Unfinished run" not in summary
    assert load_run(stopped_run.run_dir).results["cma"].stop_reasons == ["tolfun"] * 3


def test_a_run_with_restarts_resumes_bit_for_bit(stopped_run, tmp_path):
    """As tests/test_resume.py: a shorter run's checkpoint is a mid-run checkpoint of the full one."""
    short = tuple(replace(s, iterations=300 if s.key == "cma-ipop" else 40) for s in SETTINGS)
    partial = run(ExperimentConfig(name="stops", settings=short), tmp_path / "partial", show_progress=False)
    state = json.loads((partial.run_dir / "checkpoints" / "state.json").read_text())
    ipop_jobs = [j for j in state["jobs"] if j["setting"] == "cma-ipop"]
    assert any(j["optimizer"]["runs"] for j in ipop_jobs)  # mid-restart: one run ended, the next goes on
    assert not any(j["optimizer"].get("stop") for j in state["jobs"])
    for job in state["jobs"]:
        job["done"] = False
    state["finished"] = False
    rows = (partial.run_dir / "metrics.csv").read_bytes()
    state["metrics_bytes"] = len(rows)
    run_dir = tmp_path / "victim"
    shutil.copytree(stopped_run.run_dir, run_dir)
    (run_dir / "checkpoints" / "state.json").write_text(json.dumps(state))
    (run_dir / "metrics.csv").write_bytes(rows + b"cma,0,40,200,-1.0")  # a row past it, cut short
    resume(run_dir, show_progress=False)
    assert (run_dir / "metrics.csv").read_bytes() == (stopped_run.run_dir / "metrics.csv").read_bytes()
    ref = json.loads((stopped_run.run_dir / "checkpoints" / "state.json").read_text())["jobs"]
    assert json.loads((run_dir / "checkpoints" / "state.json").read_text())["jobs"] == ref
