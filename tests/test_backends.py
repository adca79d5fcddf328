"""Backends: seeded, row-independent evaluation; identical numbers on local, processes and Ray;
retries of dead workers; clear errors."""

import socket
import sys

import backend_helpers
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from policysearch.cli import main
from policysearch.errors import PolicySearchError
from policysearch.experiments import ExperimentConfig, Setting, run
from policysearch.experiments import registry
from policysearch.experiments.backends import (
    EvaluationError,
    ProcessBackend,
    RayBackend,
    fit_cost,
    make_backend,
    plan_chunks,
)
from policysearch.experiments.seeding import sample_seeds, search_rng
from policysearch.policies.controllers import LinearController
from policysearch.tasks.ball_bouncing import BallBouncing
from policysearch.tasks.ball_bouncing_steps import BallBouncingHits
from policysearch.tasks.ball_throw import BallThrow
from policysearch.tasks.base import evaluate_seeded
from policysearch.tasks.cartpole import CartPoleBalance, lqr_weights
from policysearch.tasks.gym_adapter import GymEpisodicTask
from policysearch.tasks.functions import FUNCTIONS


def cartpole_thetas(n, seed=0):
    """Controllers around the LQR gain: some balance, some fail early (mixed episode lengths)."""
    return lqr_weights()[None] * np.random.default_rng(seed).uniform(0.0, 1.5, size=(n, 4))


# ---- seeds and row independence -----------------------------------------------------------------
def test_sample_seeds_follow_the_spawn_tree():
    assert np.array_equal(sample_seeds(3, 1, 7, 10)[:4], sample_seeds(3, 1, 7, 4))  # prefix-stable
    keys = {(r, i): tuple(sample_seeds(3, r, i, 5)) for r in range(3) for i in range(3)}
    assert len(set(keys.values())) == 9  # every (repetition, iteration) gets its own seeds
    assert not np.array_equal(sample_seeds(3, 1, 7, 5), sample_seeds(4, 1, 7, 5))
    # the search generator is the one the repetition tree has always given (hw5 numbers unchanged)
    tree = np.random.SeedSequence(5).spawn(3)[2].spawn(2)[0]  # what the first release's runner used
    assert np.array_equal(search_rng(5, 2).random(4), np.random.default_rng(tree).random(4))


TASK_CASES = {
    "ball-throw": (BallThrow(), lambda n: np.random.default_rng(1).normal(0, 300, size=(n, 10))),
    "cart-pole": (CartPoleBalance(), cartpole_thetas),
    "ellipsoid": (FUNCTIONS["ellipsoid"](12), lambda n: np.random.default_rng(2).normal(size=(n, 12))),
}


@pytest.mark.parametrize("name", TASK_CASES)
@settings(max_examples=15, deadline=None)
@given(cuts=st.lists(st.integers(0, 700), max_size=6))
def test_a_row_does_not_depend_on_its_batch(name, cuts):
    """Any split of a batch into chunks gives the same returns bit for bit (what backends rely on)."""
    task, make = TASK_CASES[name]
    n = 700
    thetas, seeds = make(n), sample_seeds(0, 0, 0, n)
    whole = evaluate_seeded(task, thetas, seeds)
    edges = [0, *sorted(set(cuts)), n]
    pieces = [evaluate_seeded(task, thetas[a:b], seeds[a:b]) for a, b in zip(edges[:-1], edges[1:]) if b > a]
    assert np.array_equal(np.concatenate(pieces), whole)


def test_cartpole_seeded_episodes_equal_the_gymnasium_env_with_the_same_seeds():
    thetas, seeds = cartpole_thetas(12, seed=3), sample_seeds(1, 2, 3, 12)
    batched = CartPoleBalance().evaluate_seeded(thetas, seeds)
    env_task = GymEpisodicTask("policysearch/CartPoleBalance-v0", LinearController(4, 1, bias=False))
    assert np.array_equal(batched, env_task.evaluate_seeded(thetas, seeds))
    assert len(set(batched.round(6))) > 3  # the seeds really give different episodes


def test_tasks_without_seeded_evaluation_fall_back_to_one_generator_per_row():
    class Noisy:
        dim = 2

        def evaluate(self, thetas, rng):
            return -np.sum(thetas**2, axis=1) + rng.normal(size=thetas.shape[0])

    thetas, seeds = np.ones((5, 2)), np.arange(5, dtype=np.uint64)
    out = evaluate_seeded(Noisy(), thetas, seeds)
    expected = [-2.0 + np.random.default_rng(i).normal(size=1)[0] for i in range(5)]
    assert np.array_equal(out, expected)
    with pytest.raises(ValueError, match=r"seeds must be \(5,\)"):
        evaluate_seeded(Noisy(), thetas, seeds[:3])


@given(n=st.integers(1, 5000), fixed=st.floats(0.0, 0.5), per_sample=st.floats(1e-7, 1.0), workers=st.integers(1, 8))
def test_plan_chunks_covers_the_batch_with_chunks_worth_the_target(n, fixed, per_sample, workers):
    target = 0.1
    chunks = plan_chunks(n, (fixed, per_sample), workers, chunk_seconds=target)
    assert chunks[0][0] == 0 and chunks[-1][1] == n
    assert all(a < b for a, b in chunks) and all(b == c for (_, b), (c, _) in zip(chunks[:-1], chunks[1:]))
    smallest = min(b - a for a, b in chunks)
    if len(chunks) > 1:  # split only into chunks that carry the target's worth of work
        assert fixed + per_sample * smallest >= target * (smallest / (smallest + 1))  # rounding: +-1 sample
        assert len(chunks) * fixed <= 0.1 * (per_sample * n + workers * fixed) + 1e-12
    if len(chunks) > workers:
        assert len(chunks) % workers == 0  # whole rounds: the workers finish together
    if fixed == 0 and per_sample * n >= 2 * target * workers and n >= workers:
        assert len(chunks) >= workers  # enough work: every worker gets some
    if fixed + per_sample * n < target:
        assert len(chunks) == 1  # not worth splitting


def test_first_batches_split_per_worker_and_vectorised_tasks_stay_in_big_chunks():
    assert [b - a for a, b in plan_chunks(10, None, 3, 0.1)] == [3, 4, 3]
    # the batched cart-pole: 0.17 s per chunk whatever its size, 1 ms per episode on top
    assert len(plan_chunks(128, (0.17, 0.001), 2, 0.1)) == 1
    assert fit_cost([64, 32, 32], [0.234, 0.202, 0.202]) == pytest.approx((0.17, 0.001))
    assert fit_cost([10, 10], [0.5, 0.7]) == (0.0, pytest.approx(0.06))


# ---- process pool -------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def pool():
    backend = ProcessBackend(workers=2, chunk_seconds=0.01)
    yield backend
    backend.close()


def gym_cartpole_task():
    """One episode at a time through gymnasium: a cost linear in the batch, so chunks can be small."""
    return GymEpisodicTask("policysearch/CartPoleBalance-v0", LinearController(4, 1, bias=False))


@pytest.mark.parametrize("cost, n_chunks", [(None, 2), ((0.0, 0.01), 16), ((0.0, 0.0025), 4), ((0.17, 0.001), 1)])
def test_process_pool_returns_what_local_evaluation_returns_for_any_chunking(pool, monkeypatch, cost, n_chunks):
    # a synthetic cost model, not measured timings, decides the chunking: the same chunks on a busy machine
    monkeypatch.setattr(pool, "cost_model", None if cost is None else (lambda task: cost))
    task = gym_cartpole_task()
    thetas, seeds = cartpole_thetas(16), sample_seeds(0, 1, 2, 16)
    assert len(plan_chunks(16, pool.cost(task), 2, pool.chunk_seconds)) == n_chunks
    assert np.array_equal(pool.evaluate(task, thetas, seeds), CartPoleBalance().evaluate_seeded(thetas, seeds))


def mujoco_tasks():
    """A batch for each MuJoCo task form; the hit-by-hit one with seeded wind on the ball."""
    bouncing, hits = BallBouncing(n_steps=1500), BallBouncingHits(ball="yz", velocity_noise=0.02, max_hits=5)
    rng = np.random.default_rng(8)
    return [(bouncing, 0.02 * rng.standard_normal((6, bouncing.dim))), (hits, 0.002 * rng.standard_normal((6, hits.dim)))]


def test_mujoco_tasks_give_the_local_numbers_on_the_process_pool(pool, monkeypatch):
    monkeypatch.setattr(pool, "cost_model", lambda task: (0.0, 0.01))  # several chunks: rows split across workers
    for task, thetas in mujoco_tasks():
        seeds = sample_seeds(0, 1, 2, len(thetas))
        assert np.array_equal(pool.evaluate(task, thetas, seeds), evaluate_seeded(task, thetas, seeds))


def test_measured_chunk_costs_drive_the_next_plan(pool, monkeypatch):
    from policysearch.experiments import backends

    planned, real_plan = [], backends.plan_chunks
    monkeypatch.setattr(backends, "plan_chunks", lambda n, cost, *rest: planned.append(cost) or real_plan(n, cost, *rest))
    task = gym_cartpole_task()
    thetas, seeds = cartpole_thetas(16), sample_seeds(0, 1, 2, 16)
    pool.evaluate(task, thetas, seeds)
    measured = pool.cost(task)
    pool.evaluate(task, thetas, seeds)
    assert planned[0] is None  # nothing measured yet: one chunk per worker
    assert planned[1] == measured and all(np.isfinite(measured)) and min(measured) >= 0  # what it measures is not asserted


def test_a_dead_worker_is_replaced_and_its_chunk_retried(tmp_path):
    task = backend_helpers.DyingTask(tmp_path, deaths=2)
    thetas, seeds = cartpole_thetas(20), sample_seeds(0, 0, 0, 20)
    backend = ProcessBackend(workers=2)
    try:
        out = backend.evaluate(task, thetas, seeds)
    finally:
        backend.close()
    assert len(list(tmp_path.glob("death-*"))) == 2
    assert np.array_equal(out, CartPoleBalance().evaluate_seeded(thetas, seeds))


def test_a_worker_that_keeps_dying_gives_an_error_naming_task_and_samples(tmp_path):
    backend = ProcessBackend(workers=1, max_retries=1)
    try:
        with pytest.raises(EvaluationError, match=r"evaluating DyingTask\(\) failed on samples 0-9 of a batch of 10: a worker process died 2 times"):
            backend.evaluate(backend_helpers.DyingTask(tmp_path, deaths=99), cartpole_thetas(10), sample_seeds(0, 0, 0, 10))
    finally:
        backend.close()


def test_an_exception_in_the_task_is_reported_not_retried(pool):
    with pytest.raises(EvaluationError, match=r"BrokenTask\(\) failed on samples 0-\d+ of a batch of 8: ValueError: the simulator lost its mesh"):
        pool.evaluate(backend_helpers.BrokenTask(), cartpole_thetas(8), sample_seeds(0, 0, 0, 8))


# ---- whole runs: the same numbers everywhere ----------------------------------------------------
def mixed_config(**over):
    settings_ = (
        Setting(key="pg", task="ball-throw", initial_std=5.0, iterations=5, repetitions=3,
                optimizer_options={"learning_rate": 0.4, "baseline": "mean", "n_samples": 10}),
        Setting(key="xnes", task="ball-throw", optimizer="xnes", initial_std=5.0, iterations=4, repetitions=2),
        Setting(key="pgpe", task="cart-pole", optimizer="pgpe", initial_std=1.0, iterations=6, repetitions=3, seed=4),
        Setting(key="reinforce", task="cart-pole", optimizer="reinforce", exploration_std=1.0, iterations=2, repetitions=2,
                optimizer_options={"n_episodes": 8}),
        Setting(key="budget", task="cart-pole", optimizer="xnes", initial_std=0.5, iterations=1000, repetitions=2, episodes=24),
        # stopping rules and IPOP restarts (search.stopping): their histories travel with the jobs
        Setting(key="snes-ipop", task="rastrigin", task_options={"dim": 2}, optimizer="snes", initial_mean=3.0,
                initial_std=2.0, iterations=100000, repetitions=2, episodes=3000, optimizer_options={"restarts": "ipop"}),
    )
    return ExperimentConfig(name="mixed", settings=settings_, **over)


def run_files(result):
    state = (result.run_dir / "checkpoints" / "state.json").read_text()
    return (result.run_dir / "metrics.csv").read_bytes(), state


@pytest.fixture(scope="module")
def local_run(tmp_path_factory):
    return run(mixed_config(), tmp_path_factory.mktemp("local"), show_progress=False)


@pytest.mark.parametrize("parallel", ["jobs", "evaluations"])
def test_processes_backend_gives_the_local_numbers_bit_for_bit(local_run, tmp_path, parallel):
    result = run(mixed_config(), tmp_path, show_progress=False, backend="processes", workers=2, parallel=parallel)
    assert run_files(result) == run_files(local_run)
    assert result.results["budget"].episodes[0, -1] == 24  # the rollout budget ended it as locally
    sizes = np.diff(result.results["snes-ipop"].episodes[0])
    assert {6, 12} <= set(sizes[np.isfinite(sizes)].astype(int))  # a restart doubled the population, as locally


def test_a_local_run_computes_on_one_blas_thread_as_the_workers_do(tmp_path, monkeypatch):
    from threadpoolctl import threadpool_info, threadpool_limits

    from policysearch.experiments import runner

    def blas_threads():
        return {info["num_threads"] for info in threadpool_info() if info["user_api"] == "blas"}

    seen, loop = [], runner._loop

    def spy(*args):
        seen.append(blas_threads())
        return loop(*args)

    monkeypatch.setattr(runner, "_loop", spy)
    with threadpool_limits(limits=2, user_api="blas"):  # a caller's setting, as on a 2-core machine
        before = blas_threads()
        run(mixed_config(), tmp_path, show_progress=False, report=False)
        assert seen == [{1}] and blas_threads() == before  # restored afterwards (2 where the machine has 2 cores)


def test_the_cli_takes_backend_flags(local_run, tmp_path, capsys):
    assert main(["run", "--config", str(local_run.run_dir / "config.toml"), "--output", str(tmp_path),
                 "--backend", "processes", "--workers", "2", "--no-progress"]) == 0
    (run_dir,) = tmp_path.iterdir()
    assert (run_dir / "metrics.csv").read_bytes() == (local_run.run_dir / "metrics.csv").read_bytes()


def test_a_task_that_keeps_failing_stops_the_run_after_saving_what_finished(tmp_path, monkeypatch):
    monkeypatch.setitem(registry.TASKS, "broken", backend_helpers.BrokenTask)
    config = ExperimentConfig(name="broken", settings=(
        Setting(key="ok", task="cart-pole", optimizer="pgpe", initial_std=1.0, iterations=2, repetitions=1),
        Setting(key="bad", task="broken", optimizer="pgpe", initial_std=1.0, iterations=2, repetitions=1),
    ))
    with pytest.raises(EvaluationError, match=r"BrokenTask\(\) failed on samples .* saved in .*policysearch resume"):
        run(config, tmp_path, show_progress=False, backend="processes", workers=2, parallel="evaluations")
    (run_dir,) = tmp_path.iterdir()
    assert (run_dir / "config.toml").exists() and (run_dir / "metrics.csv").read_text().startswith("setting,")


# ---- Ray ----------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def ray_cluster():
    import ray  # CI installs every extra: never skipped
    ray.init(num_cpus=2, include_dashboard=False, logging_level="ERROR", log_to_driver=False)
    ray.cloudpickle.register_pickle_by_value(backend_helpers)  # Ray's workers cannot import tests/
    yield ray
    ray.shutdown()


@pytest.mark.parametrize("parallel", ["jobs", "evaluations"])
def test_ray_backend_gives_the_local_numbers_bit_for_bit(ray_cluster, local_run, tmp_path, parallel):
    result = run(mixed_config(), tmp_path, show_progress=False, backend="ray", parallel=parallel)
    assert run_files(result) == run_files(local_run)
    assert ray_cluster.is_initialized()  # a cluster the backend did not start is left running


def test_mujoco_tasks_give_the_local_numbers_on_ray(ray_cluster):
    backend = RayBackend(workers=2, cost_model=lambda task: (0.0, 0.01))
    for task, thetas in mujoco_tasks():
        seeds = sample_seeds(0, 1, 2, len(thetas))
        assert np.array_equal(backend.evaluate(task, thetas, seeds), evaluate_seeded(task, thetas, seeds))


def test_ray_retries_a_killed_worker_and_gets_the_same_numbers(ray_cluster, tmp_path):
    task = backend_helpers.DyingTask(tmp_path, deaths=1)
    thetas, seeds = cartpole_thetas(30), sample_seeds(0, 0, 0, 30)
    backend = RayBackend(workers=2)
    out = backend.evaluate(task, thetas, seeds)
    assert len(list(tmp_path.glob("death-*"))) == 1
    assert np.array_equal(out, CartPoleBalance().evaluate_seeded(thetas, seeds))
    with pytest.raises(EvaluationError, match=r"DyingTask\(\) failed on samples 0-29 of a batch of 30: the worker died 2 times"):
        RayBackend(workers=1, max_retries=1).evaluate(backend_helpers.DyingTask(tmp_path, deaths=99), thetas, seeds)
    with pytest.raises(EvaluationError, match=r"BrokenTask\(\) failed on samples 0-14 .*ValueError: the simulator lost its mesh"):
        backend.evaluate(backend_helpers.BrokenTask(), thetas, seeds)


# ---- bad input ----------------------------------------------------------------------------------
def test_missing_ray_says_how_to_install_it_and_writes_nothing(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray -> ImportError
    with pytest.raises(PolicySearchError, match=r"pip install 'policysearch\[ray\]'"):
        make_backend("ray")
    assert main(["run", "--iterations", "2", "--output", str(tmp_path / "out"), "--backend", "ray", "--no-progress"]) == 2
    assert "pip install 'policysearch[ray]'" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_an_unreachable_ray_address_fails_fast_with_what_to_do(tmp_path, capsys):
    with socket.socket() as probe:  # a port nobody listens on
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    assert main(["run", "--iterations", "2", "--output", str(tmp_path / "out"), "--backend", "ray",
                 "--ray-address", f"127.0.0.1:{port}", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert f"cannot reach a Ray cluster at 127.0.0.1:{port}" in err and "ray start --head" in err
    assert not (tmp_path / "out").exists()
    with pytest.raises(PolicySearchError, match="HOST:PORT"):
        make_backend("ray", ray_address="nonsense")
    with pytest.raises(ValueError, match="--ray-address needs --backend ray"):
        make_backend("processes", ray_address="127.0.0.1:1")
    with pytest.raises(ValueError, match="unknown backend 'gpu'"):
        make_backend("gpu")


def test_function_table_cells_run_on_the_pool_with_the_local_numbers(tmp_path):
    from policysearch.experiments.function_table import FunctionTable

    table = FunctionTable(algorithms={"xNES": {"optimizer": "xnes"}, "CMA-ES": {"optimizer": "cmaes"}},
                          functions=("sphere", "rosenbrock"), dims=(2, 3), seeds=2, target=1e-6)
    config = ExperimentConfig(name="table", settings=(), function_table=table)
    local = run(config, tmp_path / "local", show_progress=False)
    pooled = run(config, tmp_path / "pool", show_progress=False, backend="processes", workers=2)
    assert pooled.function_table == local.function_table
    assert local.function_table.count("(2/2)") == 8  # every cell solved, so the comparison is not vacuous
