"""A wrapper that puts a simulated human in the loop of any env with a Discrete action space."""

from __future__ import annotations

import numbers
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np

from sb3_adherence.contract import SIMULATED_HUMAN, check_action, check_discrete_action_space
from sb3_adherence.human.compliance import ComplianceFunction, HumanCompliance
from sb3_adherence.human.driver import BaselinePolicy, SimulatedDriver


class HumanComplianceWrapper(gym.Wrapper):
    """Turn an env with a Discrete action space into one with a partially compliant human in the loop.

    The action given to ``step`` is a recommendation. With probability ``theta`` the human executes it,
    otherwise a draw from ``baseline_policy``; the wrapped env receives the executed action.
    Every step's info then meets the adherence contract (see :mod:`sb3_adherence.contract`).
    The human's draws are seeded from the seed given to ``reset``, so seeded runs repeat exactly.

    :param env: the environment, with a Discrete action space
    :param baseline_policy: maps an observation to the human's own action distribution
        (an array of ``n`` probabilities), or to a single action (a deterministic human)
    :param theta: probability that the human executes the recommendation, in [0, 1]; or a callable
        ``theta(observation, recommended_action) -> probability`` (checked at every step); or a model of
        :mod:`sb3_adherence.human.compliance` (drifting, trust). The value that applied is in each step's
        ``info["compliance_probability"]``.
    :raises ValueError: when ``env`` already has a simulated human (e.g. LaneChange-v0: metadata
        ``"simulated_human"``)
    """

    def __init__(
        self,
        env: gym.Env,
        baseline_policy: BaselinePolicy,
        theta: float | ComplianceFunction | HumanCompliance = 0.5,
    ) -> None:
        # Error messages name the env, so that a bad baseline is found among several.
        self.env_name = env.spec.id if env.spec is not None else type(env.unwrapped).__name__
        if env.metadata.get(SIMULATED_HUMAN):
            raise ValueError(
                f"{self.env_name} already has a simulated human in the loop: a second one in front of it would pass "
                "each recommendation through two partial followers. Use the env without HumanComplianceWrapper, and "
                f"{env.metadata[SIMULATED_HUMAN]}."
            )
        super().__init__(env)
        self.metadata = {**env.metadata, SIMULATED_HUMAN: "pass theta to the HumanComplianceWrapper already there"}
        self.n_actions = check_discrete_action_space(env.action_space)
        if not callable(baseline_policy):
            raise TypeError(f"baseline_policy must be callable (observation -> probabilities), got {baseline_policy!r}")
        self.baseline_policy = baseline_policy
        self.driver = SimulatedDriver(theta, self.n_actions, f"The output of baseline_policy on {self.env_name}")

    @property
    def theta(self) -> float:
        """The true compliance level of the simulated human (constant models only; see ``SimulatedDriver.theta``)."""
        return self.driver.theta

    def _baseline_probs(self, observation: Any) -> np.ndarray:
        output = self.baseline_policy(observation)
        if isinstance(output, (numbers.Number, np.generic, np.ndarray)) and np.ndim(output) == 0:
            probs = np.zeros(self.n_actions)
            what = f"The action returned by baseline_policy on {self.env_name}"
            probs[check_action(output, self.n_actions, what)] = 1.0
            return probs
        return output  # SimulatedDriver.observe checks it, naming the env

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        """Reset the env and the human; seeding the env seeds the human too."""
        observation, info = self.env.reset(seed=seed, options=options)
        self.driver.start_episode(self._baseline_probs(observation), observation, seed)
        return observation, info

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        """Let the human respond to the recommended ``action`` and step the env with what it executes."""
        recommended_action = check_action(action, self.n_actions, "The recommended action")
        executed_action = self.driver.respond(recommended_action)
        observation, reward, terminated, truncated, info = self.env.step(executed_action)
        info = dict(info)
        info.update(self.driver.transition_info(self._baseline_probs(observation), observation, float(reward)))
        return observation, reward, terminated, truncated, info
