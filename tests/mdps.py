"""Small MDPs with exact answers, shared by the tests and the demo."""

import numpy as np

from sb3_adherence import HumanComplianceWrapper
from sb3_adherence.tabular import FiniteMDPEnv

# Risky shortcut or safe road. State 0: action 0 takes the safe road (state 1), action 1 the shortcut (state 2),
# action 2 gives up. The shortcut pays off only if the human then does action 1, which on its own it rarely does:
# a fully compliant human should take the shortcut, a human who complies half the time the safe road.
SHORTCUT_TRANSITIONS = np.zeros((3, 3, 3))
SHORTCUT_TRANSITIONS[0, 0, 1] = 1.0
SHORTCUT_TRANSITIONS[0, 1, 2] = 1.0
SHORTCUT_REWARDS = np.array([[0.0, 0.0, 0.0], [1.0, 0.5, 0.5], [-1.0, 2.0, -1.0]])
SHORTCUT_BASELINE = np.array([[1 / 3, 1 / 3, 1 / 3], [1 / 3, 1 / 3, 1 / 3], [0.8, 0.1, 0.1]])
GAMMA = 0.9

# The AdherenceDQN settings of the exact-MDP tests: a small net, learning from the first steps on, wide exploration
# so that every state and action keeps being tried.
EXACT_TEST_TRAINING = {
    "learning_starts": 200,
    "train_freq": 1,
    "target_update_interval": 100,
    "exploration_fraction": 0.5,
    "exploration_final_eps": 0.3,
    "buffer_size": 20_000,
    "policy_kwargs": {"net_arch": [32]},
}


def shortcut_env(theta: float) -> HumanComplianceWrapper:
    env = FiniteMDPEnv(SHORTCUT_TRANSITIONS, SHORTCUT_REWARDS)
    return HumanComplianceWrapper(env, lambda observation: SHORTCUT_BASELINE[int(np.argmax(observation))], theta)


# One state, executing action 0 pays 1, and the human's own choice is action 0 most of the time: once the agent
# has learnt to recommend action 0, recommendation and baseline coincide on most steps.
AGREEING_TRANSITIONS = np.full((1, 3, 1), 0.9)  # the episode ends with probability 0.1 at each step
AGREEING_REWARDS = np.array([[1.0, 0.0, 0.0]])
AGREEING_BASELINE = np.array([0.7, 0.15, 0.15])


def agreeing_env(theta: float) -> HumanComplianceWrapper:
    env = FiniteMDPEnv(AGREEING_TRANSITIONS, AGREEING_REWARDS)
    return HumanComplianceWrapper(env, lambda observation: AGREEING_BASELINE, theta)


# Three lanes: 0 the left lane (reward 0.5 per step), 1 the congested middle lane (-1.0), 2 the free right lane
# (1.0); the reward is the speed term of the lane driven in after the action, minus 0.1 for a lane change. Actions:
# 0 left, 1 keep, 2 right; a change off the road keeps the lane. Episodes start in the congested lane and are cut
# after 20 steps (a time limit, not a terminal state: the values are those of the discounted endless road, and the
# TD targets are deterministic given the executed action, so the Huber loss does not bias them). The driver follows
# every recommendation with probability 0.9, except "right" in the congested lane (0.15: a change out of the jam
# towards the slow trucks on the right, say). Executed, "right" is the best action there; recommended, the likely
# followed "left" is: the contextual optimum differs from every constant-theta optimum (test_contextual_compliance).
LANE_SPEED_REWARDS = np.array([0.5, -1.0, 1.0])
LANE_CHANGE_COST = 0.1
LANE_GAMMA = 0.8
LANE_EPISODE_STEPS = 20
LANE_TRANSITIONS = np.zeros((3, 3, 3))
LANE_REWARDS = np.zeros((3, 3))
for _lane in range(3):
    for _action in range(3):
        _next_lane = min(max(_lane + _action - 1, 0), 2)
        LANE_TRANSITIONS[_lane, _action, _next_lane] = 1.0
        LANE_REWARDS[_lane, _action] = LANE_SPEED_REWARDS[_next_lane] - LANE_CHANGE_COST * (_next_lane != _lane)
LANE_BASELINE = np.array([[0.0, 0.9, 0.1], [0.1, 0.8, 0.1], [0.1, 0.9, 0.0]])
LANE_THETA = np.full((3, 3), 0.9)
LANE_THETA[1, 2] = 0.15
LANE_START = 1


def lane_state(observation: np.ndarray) -> int:
    return int(np.argmax(observation))


def lane_env(theta=None) -> HumanComplianceWrapper:
    """The lane MDP with its contextual driver (``theta=None``) or with the given ``theta``."""
    env = FiniteMDPEnv(LANE_TRANSITIONS, LANE_REWARDS, initial_state=LANE_START, max_episode_steps=LANE_EPISODE_STEPS)
    if theta is None:
        theta = lambda observation, recommended: LANE_THETA[lane_state(observation), recommended]  # noqa: E731
    return HumanComplianceWrapper(env, lambda observation: LANE_BASELINE[lane_state(observation)], theta)
