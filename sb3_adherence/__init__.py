"""sb3-adherence: adherence-aware reinforcement learning for Stable-Baselines3.

``import sb3_adherence`` registers the gymnasium environments ``LaneChange-v0`` (the paper's scenario),
``LaneChangeSituations-v0`` (the same env with situations drawn per episode), ``LaneChangeSumo-v0`` (the
paper's scenario in SUMO on CARLA's Town06; needs the extra ``sumo``) and ``LaneChangeSumoSituations-v0`` (the
situations in SUMO); their packages are imported only when an environment is made.
"""

import gymnasium as gym

from sb3_adherence.adherence_dqn.adherence_dqn import AdherenceDQN
from sb3_adherence.adherence_dqn.buffers import (
    AdherenceDictReplayBuffer,
    AdherenceReplayBuffer,
    AdherenceReplayBufferSamples,
)
from sb3_adherence.adherence_dqn.compliance_net import ComplianceNet
from sb3_adherence.adherence_dqn.contextual import ContextualAdherenceDQN
from sb3_adherence.adherence_dqn.dataset import OfflineDataset, OfflineDatasetError
from sb3_adherence.adherence_dqn.estimator import ComplianceEstimator
from sb3_adherence.adherence_dqn.offline import learn_offline, record_driver_drives
from sb3_adherence.contract import AdherenceInfoError
from sb3_adherence.human.compliance import (
    ConstantCompliance,
    ContextualCompliance,
    DriftingCompliance,
    HumanCompliance,
    TrustCompliance,
    linear_drift,
)
from sb3_adherence.human.driver import SimulatedDriver
from sb3_adherence.human.wrapper import HumanComplianceWrapper
from sb3_adherence.torch_layers import EgoAttentionExtractor, SituationFeaturesExtractor

__version__ = "0.1.0"

# LaneChangeSituations-v0 is the same env with the situations' defaults (the constructor's ``scenario``).
for _env_id, _scenario in (("LaneChange-v0", "paper"), ("LaneChangeSituations-v0", "situations")):
    if _env_id not in gym.registry:
        gym.register(
            id=_env_id,
            entry_point="sb3_adherence.envs.lane_change:LaneChangeEnv",
            vector_entry_point="sb3_adherence.envs.lane_change.vector:LaneChangeVectorEnv",
            kwargs={} if _scenario == "paper" else {"scenario": _scenario},
        )
# LaneChangeSumoSituations-v0 is the SUMO env with LaneChangeSituations-v0's situations (``scenario``).
for _env_id, _scenario in (("LaneChangeSumo-v0", "paper"), ("LaneChangeSumoSituations-v0", "situations")):
    if _env_id not in gym.registry:
        gym.register(
            id=_env_id,
            entry_point="sb3_adherence.envs.sumo:LaneChangeSumoEnv",
            kwargs={} if _scenario == "paper" else {"scenario": _scenario},
        )

__all__ = [
    "AdherenceDQN",
    "AdherenceDictReplayBuffer",
    "AdherenceInfoError",
    "AdherenceReplayBuffer",
    "AdherenceReplayBufferSamples",
    "ComplianceEstimator",
    "ComplianceNet",
    "ConstantCompliance",
    "ContextualAdherenceDQN",
    "ContextualCompliance",
    "DriftingCompliance",
    "EgoAttentionExtractor",
    "SituationFeaturesExtractor",
    "HumanCompliance",
    "HumanComplianceWrapper",
    "OfflineDataset",
    "OfflineDatasetError",
    "SimulatedDriver",
    "TrustCompliance",
    "learn_offline",
    "linear_drift",
    "record_driver_drives",
]
