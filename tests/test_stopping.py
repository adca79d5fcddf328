"""Stopping rules for every episodic optimizer (issue 17: pycma's rules, reported as the reason a
repetition ended; the runner treats a stop like the end of the budget; resumable bit for bit)."""

import json

import numpy as np
import pytest

from policysearch.experiments.config import ExperimentConfig, Setting
from policysearch.experiments.registry import OPTIMIZERS, make_optimizer
from policysearch.experiments.results import stop_lines
from policysearch.experiments.runner import run

NAMES = sorted(OPTIMIZERS)
OTHERS = [n for n in NAMES if n != "cmaes"]  # CMA-ES's own forms: tests/test_cmaes_restarts.py
FULL_COVARIANCE = {"xnes", "reps", "rwr", "power", "pibb", "cmaes"}


def _sphere(thetas):
    return -np.sum((thetas - 0.5) ** 2, axis=1)


def _run(opt, rng, objective, generations):
    """Ask/tell until ``stop()`` or ``generations``; the generation it stopped at (None: never)."""
    for g in range(1, generations + 1):
        thetas = opt.ask(rng)
        opt.tell(thetas, objective(thetas))
        if opt.stop():
            return g
    return None


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("field,value", [("tolfun", -1.0), ("tolx", float("inf")), ("stop_rules", 1),
                                         ("tolstagnation", 2.5), ("max_evaluations", 0)])
def test_every_config_checks_the_stopping_fields(name, field, value):
    with pytest.raises(ValueError, match=field):
        make_optimizer(name, {field: value}, 3, 0.0, 1.0)


@pytest.mark.parametrize("name", OTHERS)
def test_rules_are_off_by_default_and_tolfun_ends_a_flat_search(name):
    flat = lambda thetas: np.full(thetas.shape[0], -3.0)  # noqa: E731  (every sample the same return)
    default = make_optimizer(name, {}, 3, 0.0, 1.0)
    assert not default.stopping_enabled and _run(default, np.random.default_rng(0), flat, 30) is None
    on = make_optimizer(name, {"stop_rules": True}, 3, 0.0, 1.0)
    # pycma's tolfun: the recent best and this generation's f all within 1e-11, from the first generation on
    n = on.ask(np.random.default_rng(1)).shape[0]
    g = _run(on, np.random.default_rng(0), flat, 100)
    assert on.evaluations == g * n
    if n > 1:
        assert g == 1 and on.stop()["tolfun"] == 1e-11
    else:  # one sample a generation (PoWER): tolfun needs a whole flat history, tolfunhist 10 generations
        assert g == 10 and on.stop() == {"tolfunhist": 1e-12}


@pytest.mark.parametrize("name", OTHERS)
def test_max_evaluations_stops_even_with_the_rules_off(name):
    opt = make_optimizer(name, {"max_evaluations": 40}, 3, 2.0, 1.0)
    g = _run(opt, np.random.default_rng(0), _sphere, 1000)
    n = opt.ask(np.random.default_rng(0)).shape[0]
    assert g == -(-40 // n) and opt.stop() == {"maxfevals": g * n} and opt.evaluations == g * n


@pytest.mark.parametrize("name", OTHERS)
def test_noeffectcoord_where_the_std_no_longer_moves_the_mean(name):
    # at |m| = 1e20 a step of 0.2 std = 0.2 rounds away (eps |m| ~ 2e4): no coordinate can move
    opt = make_optimizer(name, {"stop_rules": True, "tolfun": 0.0, "tolfunhist": 0.0}, 3, 1e20, 1.0)
    _run(opt, np.random.default_rng(0), lambda t: -np.abs(t).sum(axis=1) * 1e-20, 1)
    assert opt.stop().get("noeffectcoord") == [0, 1, 2]
    near = make_optimizer(name, {"stop_rules": True}, 3, 1.0, 1.0)
    _run(near, np.random.default_rng(0), _sphere, 1)
    assert "noeffectcoord" not in near.stop()


@pytest.mark.parametrize("name", OTHERS)
def test_the_condition_number_of_each_search_distribution(name):
    std = np.array([1.0, 1.0, 1e-5])  # condition number of the covariance 1e10
    opt = make_optimizer(name, {"stop_rules": True}, 3, 0.0, std)
    spread = (float(opt.std.min()), float(opt.std.max()))
    assert opt._condition_exceeds(1e9, *spread) and not opt._condition_exceeds(1e11, *spread)


@pytest.mark.parametrize("name", ["xnes", "snes", "pgpe", "finite-differences", "power"])
def test_tolconditioncov_ends_an_ill_conditioned_search(name):
    """Where one update keeps the spread of the stds (no refit with a regulariser), the rule fires
    after the first generation; a milder start does not."""
    options = {"stop_rules": True, "tolconditioncov": 1e8}
    opt = make_optimizer(name, options, 3, 0.0, np.array([1.0, 1.0, 1e-5]))  # 1e10 > 1e8
    _run(opt, np.random.default_rng(0), _sphere, 1)
    assert opt.stop().get("tolconditioncov") == 1e8
    mild = make_optimizer(name, options, 3, 0.0, np.array([1.0, 1.0, 1e-3]))  # 1e6
    _run(mild, np.random.default_rng(0), _sphere, 1)
    assert "tolconditioncov" not in mild.stop()


def test_full_covariance_condition_is_that_of_the_covariance_not_its_diagonal():
    """A correlated covariance with equal marginal stds: the diagonal test would not see it."""
    from policysearch.search import PIBB
    from policysearch.search.gaussian import FullGaussian

    opt = PIBB(np.zeros(2), 1.0, stop_rules=True)
    rho = 1 - 1e-15  # eigenvalues 1 +- rho: condition about 2e15
    opt.distribution = FullGaussian(np.zeros(2), np.array([[1.0, rho], [rho, 1.0]]))
    spread = (float(opt.std.min()), float(opt.std.max()))
    assert spread[1] - spread[0] < 1e-12 and opt._condition_exceeds(1e14, *spread)
    assert not opt._condition_exceeds(1e16, *spread)
    opt.iteration = 3  # the exact test runs every 10th generation; the diagonal's bound cannot see this one
    assert not opt._condition_exceeds(1e14, *spread)
    opt.iteration = 10
    assert opt._condition_exceeds(1e14, *spread)


def test_tolx_when_the_search_std_collapses():
    """SNES on the sphere shrinks its std geometrically: tolx fires once every std is below
    tolx * sigma0, not before."""
    from policysearch.search import SNES

    opt = SNES(np.full(3, 2.0), 0.5, stop_rules=True, tolx=1e-6, tolfun=0.0, tolfunhist=0.0, noeffect=False)
    rng, widest = np.random.default_rng(3), []
    while not opt.stop() and opt.iteration < 5000:
        thetas = opt.ask(rng)
        opt.tell(thetas, _sphere(thetas))
        widest.append(float(opt.std.max()))
    assert list(opt.stop()) == ["tolx"]
    assert widest[-1] < 1e-6 * 0.5 <= widest[-2] and opt.stop()["tolx"] == widest[-1]


def test_tolstagnation_on_a_noisy_plateau():
    """Returns of pure noise: no improvement of the medians, so pycma's stagnation test fires, after
    its minimum of 100 sampled generations (iteration > 500)."""
    from policysearch.search import SNES

    opt = SNES(np.zeros(2), 1.0, stop_rules=True, population_size=6)
    noise = np.random.default_rng(7)
    g = _run(opt, np.random.default_rng(0), lambda t: noise.standard_normal(t.shape[0]), 3000)
    assert g is not None and g > 500 and list(opt.stop()) == ["tolstagnation"]
    assert opt.stop()["tolstagnation"] == int(100 + 100 * 2**1.5 / 6)


def _stagnated_each_generation(opt, lam: int) -> bool:
    """pycma's tolstagnation test recomputed from the histories, every median every time."""
    T, best, median = opt.stagnation_generations, opt._best_sampled, opt._median_sampled
    span = max(T / 5 / 2, len(best) / 10)
    if span > opt.iteration:
        return False
    span = int(span)
    return bool(opt.iteration > 2 * (5 + 100 / lam) and (opt.run_evaluations - opt._best_at) / lam > T / 2
                and len(best) > 100 and 2 * span < len(best)
                and np.median(median[:span]) >= np.median(median[span:2 * span])
                and np.median(best[:span]) >= np.median(best[span:2 * span]))


@pytest.mark.parametrize("seed", [7, 8])
def test_the_cached_median_test_of_tolstagnation_decides_as_recomputed_every_generation(seed):
    """The medians change only when a history sample is taken (every 5th generation): the cached
    answer equals the recomputed one in every generation, up to and including the one that stops."""
    from policysearch.search import SNES

    opt, rng, noise = SNES(np.zeros(2), 1.0, stop_rules=True, population_size=6), np.random.default_rng(0), \
        np.random.default_rng(seed)
    decided = []
    while not opt.stop() and opt.iteration < 3000:
        thetas = opt.ask(rng)
        opt.tell(thetas, noise.standard_normal(6))
        decided.append((opt._stagnated(6), _stagnated_each_generation(opt, 6)))
    assert list(opt.stop()) == ["tolstagnation"] and decided[-1] == (True, True)
    assert all(cached == recomputed for cached, recomputed in decided)
    assert sum(recomputed for _, recomputed in decided) == 1  # it stops the first time the test holds


@pytest.mark.parametrize("name", OTHERS)
def test_the_rules_resume_bit_for_bit_through_json(name):
    options = {"stop_rules": True, "tolx": 1e-3}
    straight = make_optimizer(name, options, 3, 1.0, 1.0)
    g_straight = _run(straight, np.random.default_rng(0), _sphere, 407)

    first = make_optimizer(name, options, 3, 1.0, 1.0)
    rng = np.random.default_rng(0)
    _run(first, rng, _sphere, 7)
    state = json.loads(json.dumps(first.state_dict(), default=lambda o: o.tolist() if hasattr(o, "tolist") else o))
    resumed = OPTIMIZERS[name][0].from_state_dict(state)
    g_resumed = _run(resumed, rng, _sphere, 400)
    assert resumed.stop() == straight.stop() and resumed.evaluations == straight.evaluations
    assert (None if g_straight is None else g_straight - 7) == g_resumed
    np.testing.assert_array_equal(resumed.mean, straight.mean)


@pytest.mark.parametrize("name", ["pgpe", "policy-gradient"])
def test_batched_tells_give_the_same_stops_as_single_ones(name, tmp_path):
    """The runner tells a setting's repetitions in one batch (a stack, search.stacking): the rules see the same
    returns as one tell each, so the same repetitions stop at the same iteration."""
    from policysearch.experiments.jobs import new_job, advance

    setting = Setting(key="s", task="sphere", task_options={"dim": 3}, optimizer=name,
                      optimizer_options={"stop_rules": True, "tolx": 0.05}, initial_mean=1.0, initial_std=1.0,
                      iterations=3000, repetitions=4, seed=0)
    together = [new_job((setting,), 0, r) for r in range(4)]
    while not all(j.done for j in together):
        advance(together, (setting,), 50, on_divergence="stop")
    for r in range(4):
        alone = [new_job((setting,), 0, r)]
        while not alone[0].done:
            advance(alone, (setting,), 50, on_divergence="stop")
        assert alone[0].iteration == together[r].iteration and alone[0].optimizer.stop() == together[r].optimizer.stop()
    assert all(j.iteration < 3000 for j in together)


def test_the_runner_ends_stopped_repetitions_and_names_the_reason(tmp_path):
    flat = dict(task="sphere", task_options={"dim": 2}, initial_mean=0.0, initial_std=1e-7, iterations=60,
                repetitions=2, seed=0)  # at the optimum with a tiny std: f within 1e-11 from the start
    config = ExperimentConfig(name="stops", on_divergence="stop", settings=(
        Setting(key="on", optimizer="snes", optimizer_options={"stop_rules": True}, **flat),
        Setting(key="off", optimizer="snes", **flat)))
    result = run(config, tmp_path / "run", show_progress=False)
    on, off = result.results["on"], result.results["off"]
    assert on.episodes.shape[1] < 60 and off.episodes.shape[1] == 60
    assert all("tolfun" in reason.split("+") for reason in on.stop_reasons) and off.stop_reasons is None
    text = "\n".join(stop_lines(result))
    assert "`on` stopped: " in text and "`off`" not in text
    assert "stopped: " in result.summary_path.read_text()


def test_the_sampled_median_is_numpys():
    from policysearch.search import SNES

    rng = np.random.default_rng(5)
    for n in (1, 2, 3, 6, 15):
        opt = SNES(np.zeros(2), 1.0, stop_rules=True)
        f = rng.standard_normal(n) * 10.0 ** rng.integers(-5, 5)
        opt._record_generation(f, int(np.argmin(f)))
        assert opt._median_sampled == [float(np.median(f))]


# ---- IPOP restarts for xNES and SNES ------------------------------------------------------------
def _rastrigin(thetas):
    return -(10 * thetas.shape[1] + np.sum(thetas**2 - 10 * np.cos(2 * np.pi * thetas), axis=1))


@pytest.mark.parametrize("name", ["xnes", "snes"])
def test_ipop_restarts_double_the_population_until_max_restarts(name):
    opt = make_optimizer(name, {"restarts": "ipop", "max_restarts": 2}, 2, 3.0, 2.0)  # restarts turn the rules on
    lam0, rng, sizes = opt.population_size, np.random.default_rng(0), []
    while not opt.stop():
        thetas = opt.ask(rng)
        sizes.append(thetas.shape[0])
        opt.tell(thetas, _rastrigin(thetas))
    assert [r["population_size"] for r in opt.runs] == [lam0, 2 * lam0] and opt.population_size == 4 * lam0
    assert sorted(set(sizes)) == [lam0, 2 * lam0, 4 * lam0] and opt.evaluations == sum(sizes)
    assert all(r["stop"] and r["regime"] == "ipop" for r in opt.runs) and opt.stop()  # the last run's rules
    assert sum(r["evaluations"] for r in opt.runs) + opt.run_evaluations == opt.evaluations


@pytest.mark.parametrize("name", ["xnes", "snes"])
def test_ipop_solves_rastrigin_where_one_run_cannot(name):
    """Rastrigin d = 5 from x0 = 3, sigma0 = 2 (the issue's start), f < 1e-8 within 100,000
    evaluations, 3 seeds: one run ends in a local minimum by its rules; IPOP solves every seed
    (measured on 10 seeds: 10/10 for both, median about 20,000-23,000 evaluations; none without)."""
    def solved(options, seed):
        opt, rng, used = make_optimizer(name, options, 5, 3.0, 2.0), np.random.default_rng(seed), 0
        while used < 100_000 and not opt.stop():
            thetas = opt.ask(rng)
            returns = _rastrigin(thetas)
            used += thetas.shape[0]
            if -returns.max() < 1e-8:
                return True
            opt.tell(thetas, returns)
        return False

    assert [solved({"stop_rules": True}, s) for s in range(3)] == [False] * 3
    assert [solved({"restarts": "ipop"}, s) for s in range(3)] == [True] * 3


@pytest.mark.parametrize("name", ["xnes", "snes"])
def test_a_restarted_search_resumes_bit_for_bit(name):
    options = {"restarts": "ipop", "max_restarts": 3, "restart_box": [-4, 4]}
    straight = make_optimizer(name, options, 2, 3.0, 2.0)
    rng = np.random.default_rng(1)
    for _ in range(600):
        thetas = straight.ask(rng)
        straight.tell(thetas, _rastrigin(thetas))
    assert straight.runs, "the test needs a restart within its generations"
    first = make_optimizer(name, options, 2, 3.0, 2.0)
    rng = np.random.default_rng(1)
    for g in range(600):
        if g == 300:  # in the middle of a later run, through JSON
            state = json.loads(json.dumps(first.state_dict(), default=lambda o: o.tolist() if hasattr(o, "tolist") else o))
            first = OPTIMIZERS[name][0].from_state_dict(state)
        thetas = first.ask(rng)
        first.tell(thetas, _rastrigin(thetas))
    assert first.runs == straight.runs and first.stop() == straight.stop()
    np.testing.assert_array_equal(first.mean, straight.mean)
    np.testing.assert_array_equal(first.std, straight.std)


@pytest.mark.parametrize("name", ["xnes", "snes"])
def test_restart_options_are_checked(name):
    with pytest.raises(ValueError, match="restarts must be unset \\(no restarts\\) or 'ipop'"):
        make_optimizer(name, {"restarts": "bipop"}, 2, 0.0, 1.0)  # BIPOP is CMA-ES's
    with pytest.raises(ValueError, match="restart_box needs restarts"):
        make_optimizer(name, {"restart_box": [0, 1]}, 2, 0.0, 1.0)
    with pytest.raises(ValueError, match="max_restarts"):
        make_optimizer(name, {"max_restarts": -1}, 2, 0.0, 1.0)


def test_the_runner_takes_a_restarted_snes_population_as_it_comes(tmp_path):
    setting = Setting(key="snes-ipop", task="rastrigin", task_options={"dim": 2}, optimizer="snes",
                      optimizer_options={"restarts": "ipop"}, initial_mean=3.0, initial_std=2.0,
                      iterations=100000, episodes=4000, repetitions=2, seed=0)
    result = run(ExperimentConfig(name="ipop", on_divergence="stop", settings=(setting,)), tmp_path / "run",
                 show_progress=False)
    res = result.results["snes-ipop"]
    per_iteration = np.diff(res.episodes[0][np.isfinite(res.episodes[0])])
    assert {6, 12} <= set(per_iteration.astype(int))  # lambda0 = 4 + floor(3 ln 2) = 6, then doubled
    assert res.stop_reasons == ["budget", "budget"]  # restarts left: the rollout budget ends them
