"""Simulated systems with rewards. Episodic tasks evaluate a batch of parameter vectors; step
tasks run a batch of episodes of a policy and return ``Episodes``."""

from policysearch.tasks.ball_throw import BallThrow, ThrowTrajectory
from policysearch.tasks.base import Episodes, EpisodicTask, Policy, StepTask, check_episodes
from policysearch.tasks.cartpole import (
    CartPoleBalance,
    CartPoleConfig,
    initial_states,
    lqr_weights,
    observe,
    simulate,
    step_reward,
)
from policysearch.tasks.cartpole_env import ENV_ID as CARTPOLE_ENV_ID
from policysearch.tasks.cartpole_env import CartPoleBalanceEnv
from policysearch.tasks.functions import FUNCTIONS, Ellipsoid, Rastrigin, Rosenbrock, Sphere
from policysearch.tasks.gym_adapter import GymEpisodicTask, GymStepTask

__all__ = ["BallThrow", "CARTPOLE_ENV_ID", "CartPoleBalance", "CartPoleBalanceEnv", "CartPoleConfig", "Ellipsoid",
           "Episodes", "EpisodicTask", "FUNCTIONS", "GymEpisodicTask", "GymStepTask", "Policy", "Rastrigin",
           "Rosenbrock", "Sphere", "StepTask", "ThrowTrajectory", "check_episodes", "initial_states", "lqr_weights",
           "observe", "simulate", "step_reward"]
