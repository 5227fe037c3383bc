"""LaneChangeSumo-v0: the paper's scenario on CARLA's Town06 in SUMO (optional extra ``sumo``), see docs/sumo.md.

- :mod:`.town06`: the stretch's edges and lanes and the map to LaneChange-v0's coordinates;
- :mod:`.config`: LaneChange-v0's keys that apply on Town06, and the SUMO keys;
- :mod:`.simulation`: one SUMO simulation behind libsumo or TraCI;
- :mod:`.env`: :class:`LaneChangeSumoEnv`, the gym env.

``data/`` holds Town06's SUMO network with CARLA's licence notice and its provenance (``data/README.md``).
"""

from sb3_adherence.envs.sumo.env import LaneChangeSumoEnv

__all__ = ["LaneChangeSumoEnv"]
