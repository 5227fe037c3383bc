"""The learner: adherence-aware DQN, laid out as sb3-contrib lays out an algorithm.

- :mod:`.adherence_dqn`: :class:`AdherenceDQN`, SB3's DQN with the adherence-mixed target;
- :mod:`.buffers`: the replay buffers that store recommended, baseline and executed actions;
- :mod:`.targets`: the targets and the gradient step;
- :mod:`.estimator`: :class:`ComplianceEstimator`, the online estimate theta_hat;
- :mod:`.compliance_net`: :class:`ComplianceNet`, a learnt theta_hat(x, u) (the learner's hypothesis);
- :mod:`.offline`: recorded drives and learning from them.
"""

from sb3_adherence.adherence_dqn.adherence_dqn import AdherenceDQN
from sb3_adherence.adherence_dqn.buffers import (
    AdherenceDictReplayBuffer,
    AdherenceReplayBuffer,
    AdherenceReplayBufferSamples,
)
from sb3_adherence.adherence_dqn.compliance_net import ComplianceNet
from sb3_adherence.adherence_dqn.estimator import ComplianceEstimator
from sb3_adherence.adherence_dqn.offline import OfflineDataset, OfflineDatasetError, learn_offline, record_driver_drives
from sb3_adherence.adherence_dqn.targets import DoubleDQN

__all__ = [
    "AdherenceDQN",
    "AdherenceDictReplayBuffer",
    "AdherenceReplayBuffer",
    "AdherenceReplayBufferSamples",
    "ComplianceEstimator",
    "ComplianceNet",
    "DoubleDQN",
    "OfflineDataset",
    "OfflineDatasetError",
    "learn_offline",
    "record_driver_drives",
]
