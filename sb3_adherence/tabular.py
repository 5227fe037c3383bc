"""Finite MDPs with a partially compliant human: an env to learn in and the exact adherence-aware solution.

Useful to check a learner against the truth: :func:`solve_adherence_q` solves the adherence-aware Bellman
equation by value iteration, and :class:`FiniteMDPEnv` (wrapped in :class:`~sb3_adherence.HumanComplianceWrapper`)
is the same MDP as a gymnasium env with one-hot observations.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces


def _check_mdp(transitions: np.ndarray, rewards: np.ndarray) -> tuple[int, int]:
    transitions = np.asarray(transitions)
    if transitions.ndim != 3 or transitions.shape[0] != transitions.shape[2]:
        raise ValueError(f"transitions must have shape (n_states, n_actions, n_states), got {transitions.shape}.")
    n_states, n_actions, _ = transitions.shape
    if np.asarray(rewards).shape != (n_states, n_actions):
        raise ValueError(f"rewards must have shape ({n_states}, {n_actions}), got {np.asarray(rewards).shape}.")
    if np.any(transitions < 0) or np.any(transitions.sum(axis=2) > 1 + 1e-9):
        raise ValueError("transitions[s, a] must be non-negative and sum to at most 1 (the rest is termination).")
    return n_states, n_actions


def solve_adherence_q(
    transitions: np.ndarray,
    rewards: np.ndarray,
    baseline_probs: np.ndarray,
    theta: float,
    gamma: float,
    tolerance: float = 1e-12,
    max_iterations: int = 100_000,
) -> np.ndarray:
    """Solve the adherence-aware Bellman equation on the executed action by value iteration.

    ``Q(s, a) = R(s, a) + gamma * sum_s' P(s' | s, a) * V(s')`` with
    ``V(s') = theta * max_a' Q(s', a') + (1 - theta) * sum_b p_b(b | s') * Q(s', b)``.

    The best recommendation at ``s`` is ``argmax_a Q(s, a)``.

    :param transitions: ``P[s, a, s']``; a row summing to less than 1 terminates with the remaining probability
    :param rewards: ``R[s, a]``, the expected reward of executing ``a`` in ``s``
    :param baseline_probs: ``p_b[s, b]``, the human's own action distribution in each state
    :param theta: the compliance level
    :param gamma: the discount factor
    :param tolerance: stop when the largest change is below this
    :param max_iterations: give up after this many sweeps
    :return: ``Q`` of shape (n_states, n_actions)
    """
    n_states, n_actions = _check_mdp(transitions, rewards)
    q_values = np.zeros((n_states, n_actions))
    for _ in range(max_iterations):
        state_values = theta * q_values.max(axis=1) + (1 - theta) * (baseline_probs * q_values).sum(axis=1)
        updated = rewards + gamma * transitions @ state_values
        if np.max(np.abs(updated - q_values)) < tolerance:
            return updated
        q_values = updated
    raise RuntimeError(f"Value iteration did not converge in {max_iterations} sweeps (is gamma < 1?).")


class FiniteMDPEnv(gym.Env):
    """A finite MDP as a gymnasium env: one-hot observation of the state, Discrete actions.

    The action given to ``step`` is the one executed; wrap the env in
    :class:`~sb3_adherence.HumanComplianceWrapper` to put a partially compliant human in between.

    :param transitions: ``P[s, a, s']``; a row summing to less than 1 terminates with the remaining probability
    :param rewards: ``R[s, a]``, the (deterministic) reward of executing ``a`` in ``s``
    :param initial_state: the state every episode starts in
    :param max_episode_steps: truncate episodes after this many steps (None: never)
    """

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(
        self,
        transitions: np.ndarray,
        rewards: np.ndarray,
        initial_state: int = 0,
        max_episode_steps: int | None = None,
    ) -> None:
        self.n_states, n_actions = _check_mdp(transitions, rewards)
        self.transitions = np.asarray(transitions, dtype=np.float64)
        self.rewards = np.asarray(rewards, dtype=np.float64)
        self.initial_state = initial_state
        self.max_episode_steps = max_episode_steps
        self.observation_space = spaces.Box(0.0, 1.0, shape=(self.n_states,), dtype=np.float32)
        self.action_space = spaces.Discrete(n_actions)
        self.state = initial_state
        self.elapsed_steps = 0

    def one_hot(self, state: int) -> np.ndarray:
        """The observation of ``state``.

        :param state: a state index
        :return: its one-hot vector
        """
        observation = np.zeros(self.n_states, dtype=np.float32)
        observation[state] = 1.0
        return observation

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        """Start an episode in ``initial_state``."""
        super().reset(seed=seed)
        self.state = self.initial_state
        self.elapsed_steps = 0
        return self.one_hot(self.state), {"state": self.state}

    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool, dict]:
        """Execute ``action``; the episode terminates with the probability the transition row leaves out."""
        action = int(action)
        reward = float(self.rewards[self.state, action])
        row = self.transitions[self.state, action]
        outcomes = np.append(row, max(0.0, 1.0 - row.sum()))
        next_state = int(self.np_random.choice(self.n_states + 1, p=outcomes / outcomes.sum()))
        terminated = next_state == self.n_states
        if not terminated:
            self.state = next_state
        self.elapsed_steps += 1
        truncated = self.max_episode_steps is not None and self.elapsed_steps >= self.max_episode_steps
        return self.one_hot(self.state), reward, terminated, bool(truncated and not terminated), {"state": self.state}
