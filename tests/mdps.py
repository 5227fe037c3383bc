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
