"""LaneChange-v0, the paper's lane-change scenario, in one module per idea.

- :mod:`.config`: :class:`LaneChangeConfig`, every key with its default, unit and check;
- :mod:`.kinematics`: highway-env's vehicle models, the traffic's and the decision's rules as numba kernels;
- :mod:`.traffic`: :class:`TrafficModel`, the vehicles (spawn, decide, step, snapshot), one scene of a ``TrafficBatch``;
- :mod:`.logic`: observation, reward terms, masking, gap safety and baseline drivers on a ``TrafficSnapshot``;
- :mod:`.batch`: ``ScenarioBatch``, one env step for N scenes in a few kernel calls;
- :mod:`.human`: the scenario's humans from the config (compliance models, a ``SimulatedHumans`` per batch);
- :mod:`.env`: :class:`LaneChangeEnv`, the gym env (one scene); :mod:`.vector`: its batched vector env (N scenes);
- :mod:`.recommenders`: the recommenders that need no learning; :mod:`.planner`: a rule improved by rollouts in
  forks of the env (the simulator as a reference, not a rule);
- :mod:`.renderer`: the drawing (the only part that imports pygame; no part imports highway-env, whose models the
  kernels re-implement and ``tests/test_lane_change_fidelity.py`` checks against).
"""

from sb3_adherence.envs.lane_change.config import LaneChangeConfig
from sb3_adherence.envs.lane_change.env import LaneChangeEnv
from sb3_adherence.envs.lane_change.logic import RewardWeights, RoadLayout, TrafficSnapshot
from sb3_adherence.envs.lane_change.traffic import TrafficModel

__all__ = ["LaneChangeConfig", "LaneChangeEnv", "RewardWeights", "RoadLayout", "TrafficModel", "TrafficSnapshot"]
