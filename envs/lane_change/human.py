"""LaneChange-v0's humans from the config: their compliance models (config key ``compliance``) and their group.

- ``"constant"``: theta everywhere, always (the paper's model).
- ``"contextual"``: theta(x, u), a function of what the observation shows. Keeping the lane is followed with
  probability theta; a recommended change less readily, for two reasons that lane-changing models have used since
  Gipps (1986) and Ahmed (1999). *Perceived benefit*: a driver changes lanes to go faster, judged by the vehicle
  ahead in the target lane against the one ahead in its own lane; a change into a lane whose leader is slower
  than its own leader looks like a loss, and is followed with probability theta * ``compliance_slower_lane_factor``.
  *Perceived risk*: a change at speed (ego faster than ``compliance_high_speed_kmh``) feels riskier and is followed
  with a further factor ``compliance_high_speed_factor``. The leaders' speeds are those of the observation (a
  missing leader is the paper's virtual vehicle, at the ego's speed), so the model is a function of the
  observation alone and an agent can learn it from the observation
  (:class:`~sb3_adherence.adherence_dqn.contextual.ContextualAdherenceDQN`). The own lane's follower, which the
  env's lane speed also averages, is not observed.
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
the step info's ``compliance_probability``. The humans of a batch of scenes are one
:class:`~sb3_adherence.human.driver.SimulatedHumans` (:func:`lane_change_humans`), the same code as the
wrapper's human.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from sb3_adherence.envs.lane_change.config import KMH, LaneChangeConfig
from sb3_adherence.envs.lane_change.logic import KEEP, LEFT, N_ACTIONS, OBSERVATION_FIELDS
from sb3_adherence.human.compliance import (
    EPISODE,
    ConstantCompliance,
    DriftingCompliance,
    HumanCompliance,
    TrustCompliance,
    linear_drift,
)
from sb3_adherence.human.driver import SimulatedHumans

# What the contextual model reads in the observation: the ego's speed / limit, and the speeds / limit of the
# leaders in its own, the left and the right lane.
EGO_SPEED, LEADER_SPEED, LEFT_LEADER_SPEED, RIGHT_LEADER_SPEED = (
    OBSERVATION_FIELDS.index(field)
    for field in ("ego_speed", "leader_speed", "left_leader_speed", "right_leader_speed")
)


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
        recommended == LEFT, observations[:, LEFT_LEADER_SPEED], observations[:, RIGHT_LEADER_SPEED]
    )
    slower = change & (target_leader < observations[:, LEADER_SPEED])
    fast = change & (observations[:, EGO_SPEED] * config.speed_limit > config.compliance_high_speed_kmh * KMH)
    return (
        config.theta
        * np.where(slower, config.compliance_slower_lane_factor, 1.0)
        * np.where(fast, config.compliance_high_speed_factor, 1.0)
    )


class LaneChangeContextualCompliance(HumanCompliance):
    """The contextual model (config ``compliance="contextual"``): :func:`contextual_theta` of the observation.

    Without state, so one model serves every human of a batch (one call for all scenes).

    :param config: the env's config
    """

    def __init__(self, config: LaneChangeConfig) -> None:
        self.config = config

    def probability(self, situation: Any, recommended_action: int) -> float:
        """theta(x, u) at one observation."""
        return float(self.probabilities(np.asarray(situation)[None], np.array([recommended_action]))[0])

    def probabilities(self, situations: Sequence[Any], recommended_actions: np.ndarray) -> np.ndarray:
        """theta(x, u) at rows of observations."""
        return contextual_theta(np.asarray(situations), recommended_actions, self.config)

    def __repr__(self) -> str:
        return f"LaneChangeContextualCompliance(theta={self.config.theta})"


def drift_schedule(config: LaneChangeConfig) -> Any:
    """The drift model's theta as a function of the episode index (0 for the first episode)."""
    return linear_drift(config.theta, config.compliance_drift_final_theta, 0, config.compliance_drift_episodes)


def compliance_models(config: LaneChangeConfig, n_humans: int) -> list[HumanCompliance]:
    """The compliance model of each of ``n_humans`` humans: one shared model without state, or one each.

    :param config: the env's config
    :param n_humans: number of humans (scenes)
    :return: one model per human
    """
    if config.compliance == "drift":
        return [DriftingCompliance(drift_schedule(config), unit=EPISODE) for _ in range(n_humans)]
    if config.compliance == "trust":
        learning_rate, threshold = config.compliance_trust_learning_rate, config.compliance_trust_reward_threshold
        return [TrustCompliance(config.theta, learning_rate, threshold) for _ in range(n_humans)]
    if config.compliance == "contextual":
        return [LaneChangeContextualCompliance(config)] * n_humans
    return [ConstantCompliance(config.theta)] * n_humans


def lane_change_humans(config: LaneChangeConfig, n_humans: int) -> SimulatedHumans:
    """The humans of ``n_humans`` scenes of LaneChange-v0 with this config.

    :param config: the env's config
    :param n_humans: number of scenes
    :return: the humans, new (unseeded: the first reset seeds them)
    """
    return SimulatedHumans(compliance_models(config, n_humans), N_ACTIONS)


COMPLIANCE_KEYS = tuple(key for key in LaneChangeConfig.names() if key == "theta" or key.startswith("compliance"))


def same_human(old: LaneChangeConfig, new: LaneChangeConfig) -> bool:
    """Whether a config change keeps the human (its generator, drift clock, trust): no compliance key changed."""
    return all(old[key] == new[key] for key in COMPLIANCE_KEYS)
