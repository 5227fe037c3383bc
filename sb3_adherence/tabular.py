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

from sb3_adherence.adherence_dqn.targets import recommendation_values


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


def _check_theta_table(theta: float | np.ndarray, n_states: int, n_actions: int) -> np.ndarray:
    table = np.asarray(theta, dtype=np.float64)
    if table.ndim == 0:
        table = np.full((n_states, n_actions), table)
    if table.shape != (n_states, n_actions):
        raise ValueError(f"theta must be a number or an array of shape ({n_states}, {n_actions}), got {table.shape}.")
    if not np.all((table >= 0.0) & (table <= 1.0)):
        raise ValueError(f"theta must be in [0, 1] everywhere (probabilities of compliance), got {table.tolist()}.")
    return table


def solve_adherence_q(
    transitions: np.ndarray,
    rewards: np.ndarray,
    baseline_probs: np.ndarray,
    theta: float | np.ndarray,
    gamma: float,
    tolerance: float = 1e-12,
    max_iterations: int = 100_000,
    recommendations: np.ndarray | None = None,
) -> np.ndarray:
    """Solve the adherence-aware Bellman equation on the executed action by value iteration.

    ``Q(s, a) = R(s, a) + gamma * sum_s' P(s' | s, a) * V(s')`` with
    ``V(s') = max_u [theta(s', u) * Q(s', u) + (1 - theta(s', u)) * sum_b p_b(b | s') * Q(s', b)]``
    (see :func:`~sb3_adherence.adherence_dqn.targets.recommendation_values`). With a constant theta this is
    ``theta * max_u Q(s', u) + (1 - theta) * sum_b p_b(b | s') * Q(s', b)``.

    The best recommendation at ``s`` is ``argmax_u`` of ``recommendation_values`` (``argmax_a Q(s, a)`` when
    theta is constant).

    :param transitions: ``P[s, a, s']``; a row summing to less than 1 terminates with the remaining probability
    :param rewards: ``R[s, a]``, the expected reward of executing ``a`` in ``s``
    :param baseline_probs: ``p_b[s, b]``, the human's own action distribution in each state
    :param theta: the compliance level: a number, or ``theta[s, u]``, the probability that the human executes
        recommendation ``u`` in state ``s``
    :param gamma: the discount factor
    :param tolerance: stop when the largest change is below this
    :param max_iterations: give up after this many sweeps
    :param recommendations: if given (one action per state), evaluate this recommendation policy instead of
        optimizing: ``V(s') = theta(s', u) Q(s', u) + (1 - theta(s', u)) B(s')`` at ``u = recommendations[s']``
    :return: ``Q`` of shape (n_states, n_actions)
    """
    n_states, n_actions = _check_mdp(transitions, rewards)
    theta = _check_theta_table(theta, n_states, n_actions)
    if recommendations is not None:
        recommendations = np.asarray(recommendations)
        if recommendations.shape != (n_states,):
            raise ValueError(
                f"recommendations must hold one action per state ({n_states}), got {recommendations.shape}."
            )
    q_values = np.zeros((n_states, n_actions))
    for _ in range(max_iterations):
        values = recommendation_values(q_values, theta, baseline_probs)
        if recommendations is None:
            state_values = values.max(axis=1)
        else:
            state_values = values[np.arange(n_states), recommendations]
        updated = rewards + gamma * transitions @ state_values
        if np.max(np.abs(updated - q_values)) < tolerance:
            return updated
        q_values = updated
    raise RuntimeError(f"Value iteration did not converge in {max_iterations} sweeps (is gamma < 1?).")


def best_recommendations(
    transitions: np.ndarray, rewards: np.ndarray, baseline_probs: np.ndarray, theta: float | np.ndarray, gamma: float
) -> np.ndarray:
    """The optimal recommendation in each state, for a human with compliance ``theta`` (see :func:`solve_adherence_q`).

    :return: one action per state
    """
    q_values = solve_adherence_q(transitions, rewards, baseline_probs, theta, gamma)
    return recommendation_values(q_values, _check_theta_table(theta, *q_values.shape), baseline_probs).argmax(axis=1)


def recommendation_policy_value(
    transitions: np.ndarray,
    rewards: np.ndarray,
    baseline_probs: np.ndarray,
    theta: float | np.ndarray,
    gamma: float,
    recommendations: np.ndarray,
) -> np.ndarray:
    """The expected discounted return from each state when ``recommendations`` are made to a human with ``theta``.

    :return: ``V[s]``, shape (n_states,)
    """
    q_values = solve_adherence_q(transitions, rewards, baseline_probs, theta, gamma, recommendations=recommendations)
    values = recommendation_values(q_values, _check_theta_table(theta, *q_values.shape), baseline_probs)
    return values[np.arange(len(recommendations)), recommendations]


def reachable_states(
    transitions: np.ndarray,
    baseline_probs: np.ndarray,
    theta: float | np.ndarray,
    recommendations: np.ndarray,
    initial_state: int,
) -> np.ndarray:
    """The states reached with positive probability from ``initial_state`` under a recommendation policy.

    :return: the sorted state indices
    """
    n_states, n_actions = transitions.shape[:2]
    theta = _check_theta_table(theta, n_states, n_actions)
    # The probability of executing each action: the recommendation when the human complies, else its own choice.
    executed = (1.0 - theta[np.arange(n_states), recommendations])[:, None] * baseline_probs
    executed[np.arange(n_states), recommendations] += theta[np.arange(n_states), recommendations]
    step = np.einsum("sa,sat->st", executed, transitions) > 0
    reached = np.zeros(n_states, dtype=bool)
    reached[initial_state] = True
    frontier = reached.copy()
    while frontier.any():
        frontier = step[frontier].any(axis=0) & ~reached
        reached |= frontier
    return np.flatnonzero(reached)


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
