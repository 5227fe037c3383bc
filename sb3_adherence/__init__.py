"""sb3-adherence: adherence-aware reinforcement learning for Stable-Baselines3.

``import sb3_adherence`` registers the gymnasium environment ``LaneChange-v0`` (highway-env is imported only
when the environment is made).
"""

import gymnasium as gym

from sb3_adherence.adherence_dqn import AdherenceDQN
from sb3_adherence.buffers import AdherenceDictReplayBuffer, AdherenceReplayBuffer, AdherenceReplayBufferSamples
from sb3_adherence.compliance import HumanComplianceWrapper, SimulatedDriver
from sb3_adherence.contract import AdherenceInfoError
from sb3_adherence.estimator import ComplianceEstimator

__version__ = "0.1.0"

if "LaneChange-v0" not in gym.registry:
    gym.register(id="LaneChange-v0", entry_point="sb3_adherence.envs.lane_change:LaneChangeEnv")

__all__ = [
    "AdherenceDQN",
    "AdherenceDictReplayBuffer",
    "AdherenceInfoError",
    "AdherenceReplayBuffer",
    "AdherenceReplayBufferSamples",
    "ComplianceEstimator",
    "HumanComplianceWrapper",
    "SimulatedDriver",
]
