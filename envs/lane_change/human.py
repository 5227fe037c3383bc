"""The compliance models of LaneChange-v0's human (config key ``compliance``), vectorized over scenes.

- ``"constant"``: theta everywhere, always (the paper's model).
- ``"contextual"``: theta(x, u), a function of what the observation shows. Keeping the lane is followed with
  probability theta; a recommended change less readily, for two reasons that lane-changing models have used since
  Gipps (1986) and Ahmed (1999). *Perceived benefit*: a driver changes lanes to go faster, judged by the vehicle
  ahead in the target lane against the one ahead in its own lane; a change into a lane whose leader is slower
  than its own leader looks like a loss, and is followed with probability theta * ``compliance_slower_lane_factor``.
  *Perceived risk*: a change at speed (ego faster than ``compliance_high_speed_kmh``) feels riskier and is followed
  with a further factor ``compliance_high_speed_factor``. The leaders' speeds are those of the observation (a
  missing leader is the paper's virtual vehicle, at the ego's speed), so the model is a function of the
  observation alone and an agent can learn it from the observation (``AdherenceDQN(compliance_model=
  "contextual")``). The own lane's follower, which the env's lane speed also averages, is not observed.
- ``"drift"``: theta moves linearly from ``theta`` to ``compliance_drift_final_theta`` over
  ``compliance_drift_episodes`` episodes (a :class:`~sb3_adherence.human.compliance.DriftingCompliance` on
  episodes), constant within an episode. The clock counts the human's episodes (resets) since the env was made:
  a seeded reset reseeds the human's draws but does not turn back its clock (the drift is the human's history,
  not part of the episode). Each sub-env of the vector env counts its own.
- ``"trust"``: a :class:`~sb3_adherence.human.compliance.TrustCompliance` starting at ``theta``: after each step
  where the human followed the recommendation, trust moves ``compliance_trust_learning_rate`` of the way to 1 if
  the step's reward reached ``compliance_trust_reward_threshold`` (following paid off), else to 0 (within
  TrustCompliance's floor 0.05 and ceiling 0.95: a human never ignores or follows everything). Trust is the
  human's experience, so like the drift clock it persists across episodes and seeded resets. It depends on the
  history, which the observation does not show.

Every model's draw comes from the human's generator (seeded with the env); the theta that applied at a step is
the step info's ``compliance_probability``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from sb3_adherence.envs.lane_change.config import KMH, LaneChangeConfig
from sb3_adherence.envs.lane_change.logic import KEEP, LEFT
from sb3_adherence.human.compliance import (
    EPISODE,
    ContextualCompliance,
    DriftingCompliance,
    HumanCompliance,
    TrustCompliance,
    linear_drift,
)

# Indices in the observation (see logic.observation and the README's table): the ego's speed / limit, then the
# speeds / limit of the leaders in its own, the left and the right lane.
OBS_EGO_SPEED = 1
OBS_LEADER_SPEED = 4
OBS_LEFT_LEADER_SPEED = 7
OBS_RIGHT_LEADER_SPEED = 13


def contextual_theta(observations: np.ndarray, recommended: np.ndarray, config: LaneChangeConfig) -> np.ndarray:
    """The contextual model's theta(x, u) for rows of observations and recommendations (see the module docstring).

    :param observations: LaneChange-v0 observations, shape (n, OBSERVATION_SIZE)
    :param recommended: one recommendation per row (0 left, 1 keep, 2 right), shape (n,)
    :param config: the env's config (``theta`` and the ``compliance_*`` keys)
    :return: the probabilities of following, shape (n,)
    """
    observations = np.asarray(observations, dtype=np.float64)
    recommended = np.asarray(recommended)
    change = recommended != KEEP
    target_leader = np.where(
        recommended == LEFT, observations[:, OBS_LEFT_LEADER_SPEED], observations[:, OBS_RIGHT_LEADER_SPEED]
    )
    slower = change & (target_leader < observations[:, OBS_LEADER_SPEED])
    fast = change & (observations[:, OBS_EGO_SPEED] * config.speed_limit > config.compliance_high_speed_kmh * KMH)
    return (
        config.theta
        * np.where(slower, config.compliance_slower_lane_factor, 1.0)
        * np.where(fast, config.compliance_high_speed_factor, 1.0)
    )


def drift_schedule(config: LaneChangeConfig) -> Any:
    """The drift model's theta as a function of the episode index (0 for the first episode)."""
    return linear_drift(config.theta, config.compliance_drift_final_theta, 0, config.compliance_drift_episodes)


def human_compliance(config: LaneChangeConfig) -> float | HumanCompliance:
    """The compliance model of one scene's :class:`~sb3_adherence.human.driver.SimulatedDriver`.

    The batch computes the contextual theta for all its scenes at once (:func:`contextual_theta`); the driver's
    model is the same function of one observation, for users who ask the driver.

    :param config: the env's config
    :return: theta (constant) or the model
    """
    if config.compliance == "contextual":

        def function(observation: Any, recommended_action: int) -> float:
            return float(contextual_theta(np.asarray(observation)[None], np.array([recommended_action]), config)[0])

        return ContextualCompliance(function)
    if config.compliance == "drift":
        return DriftingCompliance(drift_schedule(config), unit=EPISODE)
    if config.compliance == "trust":
        return TrustCompliance(
            config.theta, config.compliance_trust_learning_rate, config.compliance_trust_reward_threshold
        )
    return config.theta


COMPLIANCE_KEYS = tuple(key for key in LaneChangeConfig.keys() if key == "theta" or key.startswith("compliance"))


def same_human(old: LaneChangeConfig, new: LaneChangeConfig) -> bool:
    """Whether a config change keeps the human (its generator, drift clock, trust): no compliance key changed."""
    return all(old[key] == new[key] for key in COMPLIANCE_KEYS)
