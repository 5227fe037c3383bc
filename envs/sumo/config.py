"""The config of LaneChangeSumo-v0: LaneChange-v0's keys where they apply on Town06, and a few SUMO keys.

The keys that apply are checked by :class:`~sb3_adherence.envs.lane_change.config.LaneChangeConfig` itself (one
definition of each key); the road's keys are fixed by Town06's geometry (:data:`TOWN06_ROAD`) and refused with an
error saying so, as are the keys of LaneChange-v0's own traffic model, which SUMO's driver models replace. The SUMO
keys (:class:`SumoOptions`) choose the lane-change model, the signal and the backend. LaneChangeSituations-v0's
situation keys apply too (LaneChangeSumoSituations-v0 has its defaults, :data:`SUMO_SITUATIONS_DEFAULTS`), except
a ``blocked_zone`` wholly inside Town06's junctions, where SUMO cannot stop a vehicle.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from sb3_adherence.envs.lane_change.config import SCENARIOS, SITUATIONS_DEFAULTS, LaneChangeConfig
from sb3_adherence.envs.sumo.town06 import stop_intervals

#: The paper's stretch on Town06 (see docs/sumo.md): 300 m to the stop line, 4 lanes of 3.5 m, the right two
#: turning right; the entrance joins at 114 m as a fifth lane on the left that ends (for the freeway) at 199 m.
TOWN06_ROAD = {
    "road_length": 300.0,
    "lanes_count": 4,
    "lane_width": 3.5,
    "right_turn_lanes": 2,
    "merge_zone_start": 114.0,
    "merge_zone_end": 199.0,
    "entrance_upstream_length": 100.0,
}

#: LaneChange-v0's keys whose default differs here: 0.2 s SUMO steps (SUMO's own default is 1 s), because a SUMO
#: step of this scene costs ~0.6 ms on this machine kind and 10 of them per decision would stay below 200
#: decisions/s (docs/sumo.md, Speed).
TOWN06_DEFAULTS = {"simulation_frequency": 5}

#: LaneChange-v0 keys that do not apply on Town06, with the reason given in the error.
INAPPLICABLE = {
    **dict.fromkeys(TOWN06_ROAD, "the road is Town06's (docs/sumo.md lists its geometry)"),
    **dict.fromkeys(
        (
            "max_vehicles",
            "turn_speed_kmh",
            "turn_slowdown_distance",
            "traffic_min_gap",
            "traffic_lane_change_gain",
            "traffic_give_up_time_s",
            "gap_search_speed_factor",
            "initial_entrance_positions",
            "slow_vehicles_count",
            "slow_vehicle_speed_kmh",
        ),
        "SUMO's car-following and lane-change models drive the traffic",
    ),
}

#: The defaults of LaneChangeSumoSituations-v0: LaneChangeSituations-v0's situation keys (its ``max_vehicles``, room
#: for the stopped vehicle in LaneChange-v0's arrays, does not apply).
SUMO_SITUATIONS_DEFAULTS = {key: value for key, value in SITUATIONS_DEFAULTS.items() if key not in INAPPLICABLE}

BACKENDS = ("libsumo", "traci")
LANE_CHANGE_MODELS = ("LC2013", "SL2015")
#: The baseline key's extra value: the human's own choice is what SUMO's lane-change model wants.
SUMO_BASELINE = "sumo"


@dataclass(frozen=True)
class SumoOptions:
    """The SUMO keys of LaneChangeSumo-v0.

    :param baseline: the human's own choice: ``"sumo"`` (what SUMO's lane-change model wants and could do at the
        decision), or LaneChange-v0's ``"paper"``, ``"mobil"`` or a callable, on the SUMO state
    :param lane_change_model: SUMO's lane-change model of every vehicle, ``"LC2013"`` or ``"SL2015"``
    :param traffic_light: whether the signal at the stop line runs its program (False: switched off)
    :param backend: ``"libsumo"`` (in-process, fast, one simulation per process) or ``"traci"`` (a SUMO server
        per env; the only one that can show ``sumo-gui``)
    :param gui: run ``sumo-gui`` (traci backend only)
    :param dawdling: Krauss' sigma of every driver, in [0, 1] (SUMO's default 0.5; 0: no random dawdling, the
        default, so that a reset needs no reload of SUMO, see :mod:`~.sumo.simulation`)
    :param entrance_warmup_s: seconds of the entrance flow simulated before the ego and the freeway vehicles are
        placed, so that the entrance is full at the start as in LaneChange-v0 [s]
    """

    baseline: str | Callable = SUMO_BASELINE
    lane_change_model: str = "LC2013"
    traffic_light: bool = True
    backend: str = "libsumo"
    gui: bool = False
    dawdling: float = 0.0
    entrance_warmup_s: float = 10.0

    def __post_init__(self) -> None:
        if not (callable(self.baseline) or self.baseline in (SUMO_BASELINE, "paper", "mobil")):
            raise ValueError(
                f"Config key 'baseline' is {self.baseline!r}: use 'sumo' (SUMO's lane-change model), 'paper', "
                "'mobil' or a callable (TrafficSnapshot, RoadLayout) -> probabilities over (left, keep, right)."
            )
        if self.lane_change_model not in LANE_CHANGE_MODELS:
            raise ValueError(
                f"Config key 'lane_change_model' is {self.lane_change_model!r}: use one of {LANE_CHANGE_MODELS}."
            )
        if self.backend not in BACKENDS:
            raise ValueError(f"Config key 'backend' is {self.backend!r}: use one of {BACKENDS}.")
        for key in ("traffic_light", "gui"):
            if not isinstance(getattr(self, key), bool):
                raise ValueError(f"Config key {key!r} must be True or False, got {getattr(self, key)!r}.")
        if self.gui and self.backend != "traci":
            raise ValueError("Config key 'gui' needs backend='traci': libsumo has no GUI.")
        dawdling = self.dawdling
        if isinstance(dawdling, bool) or not isinstance(dawdling, (int, float)) or not 0 <= dawdling <= 1:
            raise ValueError(f"Config key 'dawdling' must be a number in [0, 1] (Krauss' sigma), got {dawdling!r}.")
        warmup = self.entrance_warmup_s
        if isinstance(warmup, bool) or not isinstance(warmup, (int, float)) or not 0 <= warmup <= 600:
            raise ValueError(f"Config key 'entrance_warmup_s' must be a number of seconds in [0, 600], got {warmup!r}.")


SUMO_KEYS = tuple(spec.name for spec in dataclasses.fields(SumoOptions))


def sumo_config(overrides: Mapping[str, Any] | None, scenario: str = "paper") -> tuple[LaneChangeConfig, SumoOptions]:
    """The checked config of a LaneChangeSumo-v0 env: LaneChange-v0's keys on Town06's road, and the SUMO keys.

    :param overrides: {key: value}, keys of LaneChangeConfig that apply on Town06 and of :class:`SumoOptions`
    :param scenario: whose defaults ``overrides`` override: ``"paper"`` (LaneChangeSumo-v0) or ``"situations"``
        (LaneChangeSumoSituations-v0: :data:`SUMO_SITUATIONS_DEFAULTS`)
    :return: (the LaneChange-v0 config the decision logic reads, the SUMO options)
    :raises ValueError: on an unknown or inapplicable key, a bad value or scenario, naming it
    """
    if scenario not in SCENARIOS:
        raise ValueError(
            f"scenario must be one of {SCENARIOS} (LaneChangeSumo-v0, LaneChangeSumoSituations-v0), got {scenario!r}."
        )
    overrides = dict(overrides or {})
    inapplicable = sorted(set(overrides) & set(INAPPLICABLE))
    if inapplicable:
        reasons = "; ".join(f"{key!r}: {INAPPLICABLE[key]}" for key in inapplicable)
        raise ValueError(f"LaneChangeSumo-v0 config keys that do not apply on Town06: {reasons}. Leave them out.")
    unknown = sorted(set(overrides) - set(LaneChangeConfig.names()) - set(SUMO_KEYS))
    if unknown:
        raise ValueError(
            f"Unknown LaneChangeSumo-v0 config keys {unknown}. Use the SUMO keys {list(SUMO_KEYS)} or LaneChange-v0's "
            f"keys that apply on Town06 (docs/sumo.md): {sorted(set(LaneChangeConfig.names()) - set(INAPPLICABLE))}."
        )
    options = SumoOptions(**{key: overrides.pop(key) for key in SUMO_KEYS if key in overrides})
    # SUMO's own driver is not a LaneChange-v0 baseline; the others are checked and used as LaneChange-v0 uses them.
    if options.baseline != SUMO_BASELINE:
        overrides["baseline"] = options.baseline
    # LaneChange-v0's default entrance vehicles lie on its own entrance; on Town06 the warm-up fills the entrance.
    situations = SUMO_SITUATIONS_DEFAULTS if scenario == "situations" else {}
    base = LaneChangeConfig(**TOWN06_ROAD, **TOWN06_DEFAULTS, **situations, initial_entrance_positions=())
    config = LaneChangeConfig.from_dict(overrides, base=base)
    stop_intervals(config.blocked_zone)  # refuses a zone where SUMO cannot stop the blocked lane's vehicle
    return config, options
