"""The learner: adherence-aware DQN, laid out as sb3-contrib lays out an algorithm.

- :mod:`.adherence_dqn`: :class:`AdherenceDQN`, SB3's DQN with the adherence-mixed target and one constant theta;
- :mod:`.contextual`: :class:`ContextualAdherenceDQN`, the same with a learnt theta_hat(x, u) (its hypothesis);
- :mod:`.targets`: the target formulas, the conservative penalty and the gradient step;
- :mod:`.buffers`: the replay buffers that store recommended, baseline and executed actions;
- :mod:`.estimator`: :class:`ComplianceEstimator`, the online estimate theta_hat;
- :mod:`.compliance_net`: :class:`ComplianceNet`, the network of theta_hat(x, u) and p_hat(b | x);
- :mod:`.dataset`: :class:`OfflineDataset`, recorded drives of the driver alone, checked, as an ``.npz`` file;
- :mod:`.offline`: recording drives and learning from them (it uses AdherenceDQN; AdherenceDQN does not use it);
- :mod:`.checks`: the checks of the learner's arguments.
"""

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

__all__ = [
    "AdherenceDQN",
    "AdherenceDictReplayBuffer",
    "AdherenceReplayBuffer",
    "AdherenceReplayBufferSamples",
    "ComplianceEstimator",
    "ComplianceNet",
    "ContextualAdherenceDQN",
    "OfflineDataset",
    "OfflineDatasetError",
    "learn_offline",
    "record_driver_drives",
]
