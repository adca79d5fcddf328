"""The declared contracts: step tasks produce ``Episodes`` (failure visible on any step), learners
consume them through ask/tell, explorers and tasks plug in by registration, and the layers keep
to themselves."""

import ast
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from policysearch.experiments import ExperimentConfig, Setting, run
from policysearch.experiments import registry
from policysearch.policies import GaussianActionNoise, LinearController, StochasticPolicy
from policysearch.search.step_based import StepREINFORCE
from policysearch.tasks import (
    CARTPOLE_ENV_ID,
    CartPoleBalance,
    CartPoleBalanceEnv,
    CartPoleConfig,
    Episodes,
    GymStepTask,
    StepTask,
    lqr_weights,
)
from policysearch.tasks.base import check_episodes

SRC = Path(__file__).resolve().parents[1] / "src" / "policysearch"


def pushing(force):
    return lambda obs, t: np.full((obs.shape[0], 1), force)


def test_cartpole_is_a_step_task_whose_last_step_failure_is_visible():
    task = CartPoleBalance()
    assert isinstance(task, StepTask) and (task.observation_dim, task.action_dim) == (4, 1)
    initial = np.zeros((1, 4))
    fail_step = int(task.run(pushing(0.3), 1, None, initial=initial).lengths[0])  # a steady push topples it
    assert 1 < fail_step < 200
    at_horizon = CartPoleBalance(CartPoleConfig(n_steps=fail_step))
    last = at_horizon.run(pushing(0.3), 1, None, initial=initial)
    assert last.lengths[0] == fail_step and last.terminated[0] and not last.truncated[0]  # failed on its last step
    survived = CartPoleBalance(CartPoleConfig(n_steps=fail_step - 1)).run(pushing(0.3), 1, None, initial=initial)
    assert survived.truncated[0] and not survived.terminated[0]
    # the failure penalty -2 (n_steps - t) is 0 on the last step: only the flag tells failure from survival
    assert last.returns[0] == survived.returns[0]


def test_gym_step_task_gives_the_batched_cartpole_episodes_bit_for_bit():
    gym_task = GymStepTask(CARTPOLE_ENV_ID, n_steps=200)
    assert isinstance(gym_task, StepTask) and (gym_task.observation_dim, gym_task.action_dim) == (4, 1)
    controller, params = LinearController(4, 1, bias=False), lqr_weights()  # with this noise 4 of 6 episodes fail

    def policy(explorer_rng):
        return StochasticPolicy(controller, params, GaussianActionNoise(1, 1.0), 6, explorer_rng)

    ep = gym_task.run(policy(np.random.default_rng(1)), 6, np.random.default_rng(0))
    seeds = np.random.default_rng(0).integers(0, 2**31, size=6)  # the resets GymStepTask made
    initial = np.stack([CartPoleBalanceEnv().reset(seed=int(s))[1]["state"] for s in seeds])
    batched = CartPoleBalance().run(policy(np.random.default_rng(1)), 6, None, initial=initial)
    for name in ("observations", "actions", "rewards", "alive", "terminated", "truncated", "returns"):
        np.testing.assert_array_equal(getattr(ep, name), getattr(batched, name), err_msg=name)
    assert ep.terminated.any() and ep.truncated.any()  # both endings occur, so the comparison means something


def test_any_gymnasium_environment_is_a_step_task():
    task = GymStepTask("Pendulum-v1")  # max_episode_steps 200: every episode is truncated, none fails
    learner = StepREINFORCE(task.controller, np.zeros(task.controller.n_params), GaussianActionNoise(1, 0.5), n_episodes=3)
    rng = np.random.default_rng(0)
    episodes = task.run(learner.ask(rng), 3, rng)
    assert episodes.observations.shape == (3, 200, 3) and episodes.truncated.all() and not episodes.terminated.any()
    np.testing.assert_allclose(episodes.returns, episodes.rewards.sum(axis=1))
    learner.tell(episodes)
    assert learner.iteration == 1


def test_episodes_are_checked_at_the_boundary():
    ep = CartPoleBalance().run(pushing(0.0), 2, np.random.default_rng(0))
    check_episodes(ep, 2)
    with pytest.raises(ValueError, match="must return policysearch.tasks.Episodes"):
        check_episodes(object())
    both = replace(ep, terminated=np.ones(2, bool), truncated=np.ones(2, bool))
    with pytest.raises(ValueError, match="both terminated .*and truncated"):
        check_episodes(both)
    with pytest.raises(ValueError, match=r"returns must have shape \(2,\)"):
        check_episodes(replace(ep, returns=np.zeros(3)))


class LineWorld:
    """A step task written outside the library: x' = x + a, reward -x'^2, 10 steps, failure at |x| > 3."""

    observation_dim, action_dim, steps = 1, 1, 10

    def __init__(self):
        self.controller = LinearController(1, 1, bias=True)
        self.dim = self.controller.n_params

    def run(self, policy, n, rng):
        x = rng.uniform(-2, 2, n)
        obs, actions = np.zeros((n, self.steps, 1)), np.zeros((n, self.steps, 1))
        rewards, alive, live, failed = np.zeros((n, self.steps)), np.zeros((n, self.steps), bool), np.ones(n, bool), np.zeros(n, bool)
        for t in range(self.steps):
            a = policy(x[:, None], t)[:, 0]
            obs[:, t, 0], actions[:, t, 0], alive[:, t] = np.where(live, x, 0), np.where(live, a, 0), live
            x = np.where(live, x + a, x)
            rewards[:, t] = np.where(live, -(x**2), 0.0)
            failed |= live & (np.abs(x) > 3)
            live &= np.abs(x) <= 3
        return Episodes(obs, actions, rewards, alive, failed, ~failed, rewards.sum(1))


class DoubledNoise(GaussianActionNoise):
    """An explorer written outside the library: Gaussian noise of twice the std it is given."""

    def __init__(self, n_actions=1, std=1.0):
        super().__init__(n_actions, 2.0 * np.asarray(std, dtype=float))


def test_a_new_step_task_and_a_new_explorer_plug_in_by_registration(tmp_path, monkeypatch):
    monkeypatch.setitem(registry.TASKS, "line-world", LineWorld)
    monkeypatch.setitem(registry.EXPLORERS, "doubled", DoubledNoise)
    config = ExperimentConfig(name="plug", settings=(
        Setting(key="reinforce", task="line-world", optimizer="reinforce", exploration_std=0.25, iterations=40,
                repetitions=2, optimizer_options={"n_episodes": 20, "learning_rate": 0.002, "baseline": "mean",
                                                  "exploration": "doubled"}),
    ))
    result = run(config, tmp_path, show_progress=False).results["reinforce"]
    np.testing.assert_allclose(result.mean_std, 0.5)  # the registered explorer ran (twice the given std)
    first, last = result.mean_return[:, :5].mean(), result.mean_return[:, -5:].mean()
    assert last > first + 2  # REINFORCE learned x -> 0 on a task the library has never seen


def test_a_step_learner_sees_only_episodes():
    learner = StepREINFORCE(LinearController(1, 1, bias=True), np.zeros(2), GaussianActionNoise(1, 0.3), n_episodes=5)
    task, rng = LineWorld(), np.random.default_rng(0)
    policy = learner.ask(rng)
    assert isinstance(policy, StochasticPolicy) and policy.n_episodes == 5
    before = learner.mean
    learner.tell(task.run(policy, 5, rng))
    assert learner.iteration == 1 and not np.array_equal(learner.mean, before)
    with pytest.raises(ValueError, match=r"observations must have shape \(5, T, O\)"):
        learner.tell(task.run(learner.ask(rng), 4, rng))


def test_importing_the_package_registers_the_environments():
    code = ("import sys, gymnasium, policysearch; assert 'policysearch.tasks.cartpole_env' not in sys.modules; "
            "env = gymnasium.make('policysearch/CartPoleBalance-v0'); print(env.reset(seed=0)[0].shape)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "(4,)"


def test_public_names():
    import policysearch.policies as policies
    import policysearch.search as search
    import policysearch.tasks as tasks

    assert {"StepREINFORCE", "StepENAC", "StepREINFORCEConfig", "StepENACConfig"} <= set(search.__all__)
    assert {"GaussianActionNoise", "HeldActionNoise", "StateDependentExploration", "LinearController",
            "MLPController"} <= set(policies.__all__)
    assert {"simulate", "lqr_weights", "initial_states", "Episodes", "StepTask", "GymStepTask"} <= set(tasks.__all__)
    for module in (policies, search, tasks):
        assert all(hasattr(module, name) for name in module.__all__)


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module:
            found.add(node.module)
        elif isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
    return found


def test_the_layers_keep_to_themselves():
    specific_tasks = {f"policysearch.tasks.{p.stem}" for p in (SRC / "tasks").glob("*.py") if p.stem not in ("__init__", "base")}
    for layer in ("experiments", "search"):
        for path in (SRC / layer).glob("*.py"):
            assert not (_imports(path) & specific_tasks), f"{path.name} imports a specific task"
    for path in (SRC / "policies").glob("*.py"):
        assert not any(m.startswith(("policysearch.search", "policysearch.experiments")) for m in _imports(path)), path.name
    for path in SRC.rglob("*.py"):
        lines = len(path.read_text().splitlines())
        assert lines <= 420, f"{path.relative_to(SRC)} has {lines} lines"
