"""The Jordan network: output feedback, batched over episodes, and its exact scores through the
recurrence (back-propagation through time) checked against finite differences."""

import numpy as np
import pytest

from policysearch.policies import GaussianActionNoise, JordanController, MLPController, StochasticPolicy, episode_scores
from policysearch.search import StepREINFORCE
from policysearch.tasks import CartPoleBalance

RNG = np.random.default_rng(3)


@pytest.mark.parametrize("output", ["tanh", "linear"])
def test_steps_feed_the_output_back_and_sequence_repeats_them(output):
    net = JordanController(3, 4, 2, output=output)
    assert net.n_params == 4 * (3 + 2) + 4 + 2 * 4 + 2  # as MLPController(3 + 2, 4, 2)
    params, obs = net.init_params(RNG, 0.7), RNG.normal(size=(5, 6, 3))
    state, outputs = net.initial_state(5), []
    for t in range(6):
        y, state = net.step(params, obs[:, t], state)
        outputs.append(y)
    np.testing.assert_array_equal(net.sequence(params, obs), np.stack(outputs, axis=1))
    # step 0 is the feed-forward net on [o, 0]; later steps see the previous output
    mlp = MLPController(5, 4, 2)
    first = mlp(params, np.hstack([obs[:, 0], np.zeros((5, 2))]))
    np.testing.assert_allclose(outputs[0], np.tanh(first) if output == "tanh" else first, rtol=1e-12)
    assert not np.allclose(net.step(params, obs[:, 1], np.zeros((5, 2)))[0], outputs[1])  # the feedback matters
    # one parameter vector per row equals the rows run one by one
    rows = net.init_params(RNG, 0.7) + 0.1 * RNG.normal(size=(5, net.n_params))
    batched = net.sequence(rows, obs)
    for i in range(5):
        np.testing.assert_allclose(batched[i], net.sequence(rows[i], obs[i : i + 1])[0], rtol=1e-12)


@pytest.mark.parametrize("output", ["tanh", "linear"])
def test_sequence_scores_are_the_gradient_through_time(output):
    net = JordanController(2, 3, 2, output=output)
    params, obs, s = net.init_params(RNG, 0.8), RNG.normal(size=(4, 7, 2)), RNG.normal(size=(4, 7, 2))

    def objective(p):  # sum_t s_t . y_t per episode
        return np.einsum("nto,nto->n", s, net.sequence(p, obs))

    h, numeric = 1e-6, np.zeros((4, net.n_params))
    for k in range(net.n_params):
        step = np.zeros(net.n_params)
        step[k] = h
        numeric[:, k] = (objective(params + step) - objective(params - step)) / (2 * h)
    np.testing.assert_allclose(net.sequence_scores(params, obs, s), numeric, rtol=1e-6, atol=1e-8)


def test_a_stochastic_jordan_policy_on_the_cartpole_has_the_exact_likelihood_gradient():
    net, noise = JordanController(4, 3, 1), GaussianActionNoise(1, 0.4)
    params = net.init_params(RNG, 0.5)
    episodes = CartPoleBalance().run(StochasticPolicy(net, params, noise, 6, np.random.default_rng(1)), 6,
                                     np.random.default_rng(0))
    assert len(set(episodes.lengths)) > 1  # ragged episodes: the mask is exercised

    def log_likelihood(p):  # sum over the steps taken of log N(a_t; y_t(p), sigma^2), up to a constant
        mean = net.sequence(p, np.where(episodes.alive[..., None], episodes.observations, 0.0))
        diff = np.where(episodes.alive[..., None], episodes.actions - mean, 0.0)
        return -0.5 * np.sum(diff**2, axis=(1, 2)) / noise.std[0] ** 2

    h, numeric = 1e-6, np.zeros((6, net.n_params))
    for k in range(net.n_params):
        step = np.zeros(net.n_params)
        step[k] = h
        numeric[:, k] = (log_likelihood(params + step) - log_likelihood(params - step)) / (2 * h)
    scores = episode_scores(net, params, noise, episodes, include_exploration=False)
    np.testing.assert_allclose(scores, numeric, rtol=1e-5, atol=1e-6)


def test_step_based_learners_take_a_recurrent_controller():
    net = JordanController(4, 3, 1)
    learner = StepREINFORCE(net, np.zeros(net.n_params), GaussianActionNoise(1, 0.5), n_episodes=8, baseline="mean",
                            learning_rate=1e-4)
    task, rng = CartPoleBalance(), np.random.default_rng(0)
    for _ in range(3):
        policy = learner.ask(rng)
        learner.tell(task.run(policy, policy.n_episodes, rng))
    assert learner.iteration == 3 and np.all(np.isfinite(learner.mean)) and np.any(learner.mean != 0)


@pytest.mark.parametrize("shared", [True, False])
def test_each_rows_outputs_are_bitwise_independent_of_the_batch(shared):
    # the Jordan net contracts its layers by stacked BLAS products (controllers.matvec): a row's numbers
    # must not depend on its batch (the backends split batches anywhere), at the robot tasks' widths
    net = JordanController(41, 20, 11)
    rng = np.random.default_rng(7)
    n = 37
    params = net.init_params(rng, 0.3) if shared else net.init_params(rng, 0.3) + 0.1 * rng.normal(size=(n, net.n_params))
    obs = rng.normal(size=(n, 5, 41))
    batched = net.sequence(params, obs)
    for lo, hi in ((0, 1), (3, 4), (5, 21), (20, 37), (36, 37)):
        part = params if shared else params[lo:hi]
        np.testing.assert_array_equal(net.sequence(part, obs[lo:hi]), batched[lo:hi])
    # and the products equal the sequential sums to rounding
    from policysearch.policies.controllers import _contract, matvec

    w, x = rng.normal(size=(n, 20, 52)), rng.normal(size=(n, 52))
    np.testing.assert_allclose(matvec(w, x), _contract(w, x), rtol=1e-12, atol=1e-12)
