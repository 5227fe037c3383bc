"""The simulator as a recommender: rollouts that improve a rule, a reference for how much advice can gain.

:class:`RolloutPlanner` is Bertsekas' rollout algorithm (one step of policy improvement, estimated by Monte Carlo)
on a base rule of :mod:`.recommenders`: at each decision it tries every recommendation in forks of the env
(:meth:`~.env.LaneChangeEnv.fork`), follows the rule from there to the episode's end, and recommends the
recommendation with the highest mean return. Improving on a policy this way cannot make it worse in expectation,
so the planner's return minus the rule's is an estimate of a lower bound of what the scenario leaves to a
recommender beyond that rule.

It is not a recommender that needs no learning: it uses what no recommender has, the true simulator and the
driver's true compliance and own policy. The benchmarks run it as a reference (``benchmarks.runner.specs``,
``rollouts``), never as "the best rule".
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from sb3_adherence.envs.lane_change.logic import N_ACTIONS
from sb3_adherence.envs.lane_change.recommenders import Recommender


class RolloutPlanner:
    """Recommend by rollouts of ``base`` in forks of ``env`` (an observation -> action policy of the env).

    At each call, fork ``k`` of every recommendation is seeded alike (common random numbers), so that the
    recommendations' estimates differ by what they do, not by the traffic each happened to draw. Ties go to the
    base rule's own recommendation. The estimates are noisy (a rollout's return after two recommendations part
    ways has a spread of tens), and the largest of three noisy means overstates its own value: with
    ``min_standard_errors`` the planner leaves the rule only for a recommendation whose mean gain over the rule's,
    rollout by rollout, exceeds that many standard errors of the gain.

    :param base: the rule followed after the first step of every rollout
    :param env: the env the planner recommends in (a ``LaneChangeEnv`` or a wrapper of one)
    :param n_rollouts: rollouts per recommendation and decision
    :param seed: seed of the rollouts' seeds (the planner's runs are reproducible from the episodes' seeds and this)
    :param min_standard_errors: how sure a gain over the rule must be to leave it (0: any gain)
    """

    def __init__(
        self, base: Recommender, env: gym.Env, n_rollouts: int, seed: int = 0, min_standard_errors: float = 0.0
    ) -> None:
        if not isinstance(n_rollouts, int) or n_rollouts < 1:
            raise ValueError(f"RolloutPlanner needs n_rollouts >= 1 (an int), got {n_rollouts!r}.")
        if min_standard_errors < 0 or (min_standard_errors > 0 and n_rollouts < 2):
            raise ValueError(f"RolloutPlanner needs min_standard_errors >= 0, and n_rollouts >= 2 to use it; got "
                             f"{min_standard_errors!r} with n_rollouts {n_rollouts}.")  # fmt: skip
        self.base, self.env, self.n_rollouts = base, env.unwrapped, n_rollouts
        self.min_standard_errors = min_standard_errors
        self.rng = np.random.default_rng(seed)

    def rule_action(self, env: Any) -> int:
        """The base rule's recommendation in ``env``'s current state."""
        return int(self.base(env.snapshot(), env.layout))

    def rollout_return(self, env: Any, first: int) -> float:
        """The return from ``env``'s state of recommending ``first`` and then following the base rule."""
        total, action = 0.0, first
        while True:
            _, reward, terminated, truncated, _ = env.step(action)
            total += float(reward)
            if terminated or truncated:
                return total
            action = self.rule_action(env)

    def rollout_returns(self) -> np.ndarray:
        """Shape (n_actions, n_rollouts): the return of each rollout of each recommendation (column k: one seed)."""
        seeds = self.rng.integers(2**63, size=self.n_rollouts).tolist()
        return np.array([
            [self.rollout_return(self.env.fork(seed), action) for seed in seeds] for action in range(N_ACTIONS)
        ])  # fmt: skip

    def action_values(self) -> np.ndarray:
        """The mean rollout return of each recommendation from the env's current state."""
        return self.rollout_returns().mean(axis=1)

    def __call__(self, observation: Any) -> int:
        """The recommendation at the env's current state (the planner reads the state, not ``observation``)."""
        returns = self.rollout_returns()
        own = self.rule_action(self.env)
        gains = returns - returns[own]  # paired by seed: the rule's own row is 0
        means = gains.mean(axis=1)
        if self.min_standard_errors > 0:
            errors = gains.std(axis=1, ddof=1) / np.sqrt(self.n_rollouts)
            means = np.where(means > self.min_standard_errors * errors, means, 0.0)
        best = int(np.argmax(means))
        return best if means[best] > 0 else own
