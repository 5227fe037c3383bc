"""sb3-adherence: adherence-aware reinforcement learning for Stable-Baselines3.

``import sb3_adherence`` registers the gymnasium environment ``LaneChange-v0`` (highway-env is imported only
when the environment is made).
"""

import gymnasium as gym

from sb3_adherence.adherence_dqn import AdherenceDQN
from sb3_adherence.buffers import AdherenceDictReplayBuffer, AdherenceReplayBuffer, AdherenceReplayBufferSamples
from sb3_adherence.compliance import HumanComplianceWrapper, SimulatedDriver
from sb3_adherence.compliance_model import ComplianceNet
from sb3_adherence.contract import AdherenceInfoError
from sb3_adherence.double_dqn import DoubleDQN
from sb3_adherence.estimator import ComplianceEstimator
from sb3_adherence.human_compliance import (
    ConstantCompliance,
    ContextualCompliance,
    DriftingCompliance,
    HumanCompliance,
    TrustCompliance,
    linear_drift,
)
from sb3_adherence.offline import OfflineDataset, OfflineDatasetError, learn_offline, record_driver_drives

__version__ = "0.1.0"

if "LaneChange-v0" not in gym.registry:
    gym.register(
        id="LaneChange-v0",
        entry_point="sb3_adherence.envs.lane_change:LaneChangeEnv",
        vector_entry_point="sb3_adherence.envs.lane_change.vector:LaneChangeVectorEnv",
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
    "ContextualCompliance",
    "DoubleDQN",
    "DriftingCompliance",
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
