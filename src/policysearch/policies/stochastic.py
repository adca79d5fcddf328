"""A stochastic policy: a deterministic controller with its parameters, made explorative by an
explorer, over a batch of episodes; and its log-likelihood scores."""

from __future__ import annotations

import numpy as np

from policysearch.tasks.base import check_episodes


class StochasticPolicy:
    """``policy(obs (N, O), t) -> actions (N, A)``: ``explorer.perturb`` around ``controller(params, obs)``.

    Built for one batch of ``n_episodes`` episodes: the explorer's per-episode draws (SDE's
    matrices) are made here, from ``rng``, which the policy keeps drawing its per-step noise from.
    A recurrent controller (``controller.recurrent``) carries its state from step to step and
    starts afresh at ``t = 0``.
    """

    def __init__(self, controller, params, explorer, n_episodes: int, rng: np.random.Generator) -> None:
        self.controller, self.explorer, self.n_episodes, self.rng = controller, explorer, int(n_episodes), rng
        self.params = np.array(params, dtype=float)
        self._state = None
        explorer.begin(rng, self.n_episodes)

    def __call__(self, observations, t: int) -> np.ndarray:
        if getattr(self.controller, "recurrent", False):
            if t == 0 or self._state is None:
                self._state = self.controller.initial_state(np.shape(observations)[0])
            mean, self._state = self.controller.step(self.params, observations, self._state)
        else:
            mean = self.controller(self.params, observations)
        return self.explorer.perturb(self.rng, mean, observations, t)

    def scores(self, episodes, weights=None, include_exploration: bool = True) -> np.ndarray:
        """Episode-summed scores ``sum_t w_t grad log pi(a_t | s_t)``, ``(N, P [+ n_expl])``."""
        return episode_scores(self.controller, self.params, self.explorer, episodes, weights, include_exploration)


def episode_scores(controller, params, explorer, episodes, weights=None, include_exploration=True) -> np.ndarray:
    """Episode-summed scores ``sum_t w_t grad log pi(a_t | s_t)``, ``(N, P [+ n_expl])``.

    ``grad_theta log pi_t = J_f(s_t)^T d log pi_t / d f_t`` ([RS10] eq. 7-9, chain rule), ``J_f`` from ``controller.jacobian``.
    """
    obs, actions, _, alive = check_episodes(episodes)
    params = np.asarray(params, dtype=float)
    if getattr(controller, "recurrent", False):  # the outputs depend on the past: through the whole sequence
        mean_actions = np.where(alive[..., None], controller.sequence(params, obs), 0.0)
        score_mean, score_expl = explorer.score(obs, actions, mean_actions, alive, weights)
        theta_scores = controller.sequence_scores(params, obs, np.where(alive[..., None], score_mean, 0.0))
        return np.hstack([theta_scores, score_expl]) if include_exploration else theta_scores
    n, steps, n_act = actions.shape
    taken = obs[alive]  # (M, O): the controller is evaluated only where a step was taken
    mean_actions = np.zeros_like(actions)
    mean_actions[alive] = controller(params, taken)
    score_mean, score_expl = explorer.score(obs, actions, mean_actions, alive, weights)
    jac = np.asarray(controller.jacobian(params, taken), dtype=float)
    if jac.shape != (len(taken), n_act, params.size):
        raise ValueError(f"controller.jacobian must return shape {(len(taken), n_act, params.size)}, got {jac.shape}")
    per_step = np.zeros((n, steps, params.size))
    per_step[alive] = np.einsum("map,ma->mp", jac, score_mean[alive])
    theta_scores = per_step.sum(axis=1)
    return np.hstack([theta_scores, score_expl]) if include_exploration else theta_scores
