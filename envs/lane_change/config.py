"""The configuration of LaneChange-v0: one definition of every key, with its default, unit and validation.

:class:`LaneChangeConfig` is a frozen dataclass; its fields are the env's config keys (documented in the README,
section LaneChange-v0). Building one checks every value, so a bad value fails with an error that names the key,
its expected type and its range. The road as the decision logic sees it (:class:`RoadLayout`) and the reward's
weights (:class:`RewardWeights`) are built from it, so no default is repeated elsewhere.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any

from sb3_adherence.envs.lane_change.config_checks import checked
from sb3_adherence.envs.lane_change.logic import (
    RIGHT_TURN,
    STRAIGHT,
    VEHICLE_LENGTH,
    RewardWeights,
    RoadLayout,
)

MS_TO_KMH = 3.6  # [km/h] per m/s
KMH = 1.0 / MS_TO_KMH  # [m/s] per km/h

_DEFAULT_FIXED_VEHICLES = (
    (25.0, 0, RIGHT_TURN),
    (60.0, 0, RIGHT_TURN),
    (110.0, 0, STRAIGHT),
    (150.0, 0, RIGHT_TURN),
    (35.0, 1, STRAIGHT),
    (90.0, 1, STRAIGHT),
    (150.0, 1, RIGHT_TURN),
    (200.0, 1, STRAIGHT),
    (200.0, 2, RIGHT_TURN),
    (240.0, 2, RIGHT_TURN),
    (230.0, 3, RIGHT_TURN),
)

# Upper bounds of the numeric keys, in the keys' units. Where a physical limit exists it is the bound; the
# others are bounded so that the env's arithmetic stays finite (IDM raises speeds to the 4th power, rewards go
# through float32 in SB3's VecEnv) and a step stays short.
MAX_SPEED_KMH = 250.0  # [km/h] beyond any road vehicle's speed
MAX_LENGTH = 10_000.0  # [m] a 10 km approach (longer: the position observation, x / road_length, loses resolution)
MAX_GAP = 100.0  # [m] a gap the safety checks ask for
MAX_FREQUENCY = 1_000  # [Hz] 1 ms frames: a decision simulates simulation_frequency / policy_frequency frames
MAX_DURATION_S = 3_600.0  # [s] an hour (an episode, a headway, a waiting time)
MAX_LANE_CHANGE_S = 60.0  # [s]
MAX_LANE_WIDTH = 10.0  # [m]
MAX_LANES = 10  # [lanes]
MAX_VEHICLES = 200  # [vehicles] the per-frame kernels are quadratic in the vehicles of a scene
MAX_ACCELERATION = 20.0  # [m/s^2] 2 g, beyond any car's braking
MAX_SPEED_DIFFERENCE = MAX_SPEED_KMH / MS_TO_KMH  # [m/s]
MAX_SCREEN_PX = 8_192  # [px] a side of the frame (8K is 7680 x 4320); pygame allocates width x height x 4 bytes
# No physical limit: a reward weight or penalty of at most 1e6 keeps a step's reward (a few terms of at most
# ~100 each, times their weights) far within float32; the drift's length is an episode count.
MAX_WEIGHT = 1e6
MAX_EPISODES = 10**9  # [episodes]


def _key(
    default: Any,
    unit: str,
    check: str,
    *,
    minimum: int | None = None,
    maximum: float | None = None,
    factory: bool = False,
) -> Any:
    """A config key: its default, unit, check ("positive", "non_negative", "probability", "rate", "int", ...).

    ``minimum`` is the smallest value of an "int" key, ``maximum`` the (inclusive) upper bound of a numeric key.
    """
    metadata = {"unit": unit, "check": check, "minimum": minimum, "maximum": maximum}
    if factory:
        return field(default_factory=lambda: default, metadata=metadata)
    return field(default=default, metadata=metadata)


@dataclass(frozen=True)
class LaneChangeConfig(Mapping):
    """Every tunable of LaneChange-v0 (see the README, section LaneChange-v0, for what each one does).

    Build it from keyword arguments or with :meth:`from_dict`; both check every value. It is a read-only mapping
    of key to value, read as highway-env's config dicts are: ``config["key"]``, ``config.get("key")``, ``in``,
    ``keys()``, ``items()``, and it equals a dict of the same items.
    """

    # Simulation
    simulation_frequency: int = _key(10, "Hz", "int", minimum=1, maximum=MAX_FREQUENCY)
    policy_frequency: int = _key(1, "Hz", "int", minimum=1, maximum=MAX_FREQUENCY)
    time_limit_s: float = _key(120.0, "s", "positive", maximum=MAX_DURATION_S)
    # Road
    road_length: float = _key(300.0, "m", "positive", maximum=MAX_LENGTH)
    lanes_count: int = _key(4, "lanes", "int", minimum=2, maximum=MAX_LANES)
    lane_width: float = _key(3.5, "m", "positive", maximum=MAX_LANE_WIDTH)
    speed_limit_kmh: float = _key(55.0, "km/h", "positive", maximum=MAX_SPEED_KMH)
    solid_zone_length: float = _key(45.0, "m", "positive", maximum=MAX_LENGTH)
    right_turn_lanes: int = _key(2, "lanes", "int", minimum=1, maximum=MAX_LANES)
    entrance_upstream_length: float = _key(100.0, "m", "positive", maximum=MAX_LENGTH)
    merge_zone_start: float = _key(20.0, "m", "non_negative", maximum=MAX_LENGTH)
    merge_zone_end: float = _key(110.0, "m", "positive", maximum=MAX_LENGTH)
    # Traffic
    entrance_speed_kmh: float = _key(20.0, "km/h", "positive", maximum=MAX_SPEED_KMH)
    entrance_headway_s: float = _key(1.5, "s", "positive", maximum=MAX_DURATION_S)
    entrance_right_turn_probability: float = _key(0.8, "", "probability")
    initial_entrance_positions: tuple[float, ...] = _key(
        (-20.0, 10.0, 30.0, 50.0, 70.0, 90.0, 105.0), "m", "positions", factory=True
    )
    fixed_vehicles: tuple[tuple[float, int, int], ...] = _key(_DEFAULT_FIXED_VEHICLES, "[m, lane, 0|1]", "vehicles")
    random_vehicles_count: int = _key(6, "vehicles", "int", minimum=0, maximum=MAX_VEHICLES)
    freeway_right_turn_probability: float = _key(0.5, "", "probability")
    max_vehicles: int = _key(24, "vehicles", "int", minimum=1, maximum=MAX_VEHICLES)
    turn_speed_kmh: float = _key(10.0, "km/h", "positive", maximum=MAX_SPEED_KMH)
    turn_slowdown_distance: float = _key(100.0, "m", "non_negative", maximum=MAX_LENGTH)
    traffic_min_gap: float = _key(1.0, "m", "non_negative", maximum=MAX_GAP)
    traffic_lane_change_gain: float = _key(0.5, "m/s^2", "non_negative", maximum=MAX_ACCELERATION)
    traffic_give_up_time_s: float = _key(10.0, "s", "positive", maximum=MAX_DURATION_S)
    gap_search_speed_factor: float = _key(0.35, "", "probability")
    # Situations, drawn per episode from the episode's seed (see the docs, "Situations"); the defaults are the
    # paper's scenario (no draw at all), LaneChangeSituations-v0 sets its own (SITUATIONS_DEFAULTS).
    ego_start_lanes: tuple[int, ...] = _key((0,), "lanes", "lanes", factory=True)
    ego_right_turn_probability: float = _key(0.0, "", "probability")
    missed_route_penalty: float = _key(0.0, "reward", "non_negative", maximum=MAX_WEIGHT)
    blocked_lane_probability: float = _key(0.0, "", "probability")
    blocked_zone: tuple[float, ...] = _key((80.0, 200.0), "m", "positions", factory=True)
    entrance_flood_probability: float = _key(0.0, "", "probability")
    entrance_flood_right_turn_probability: float = _key(0.1, "", "probability")
    slow_vehicles_count: int = _key(0, "vehicles", "int", minimum=0, maximum=MAX_VEHICLES)
    slow_vehicle_speed_kmh: float = _key(20.0, "km/h", "positive", maximum=MAX_SPEED_KMH)
    situation_observation: bool = _key(False, "", "bool")
    # A rule of recommenders.RULES whose advice at each returned observation the step info reports (a learner's input).
    reference_recommender: str | None = _key(None, "", "recommender")
    # Ego and human
    theta: float = _key(0.5, "", "probability")
    # How theta depends on the situation or changes over episodes (see compliance.py for the models and why).
    compliance: str = _key("constant", "", "compliance")
    compliance_slower_lane_factor: float = _key(0.3, "", "probability")
    compliance_high_speed_factor: float = _key(0.6, "", "probability")
    compliance_high_speed_kmh: float = _key(40.0, "km/h", "non_negative", maximum=MAX_SPEED_KMH)
    compliance_drift_final_theta: float = _key(0.2, "", "probability")
    compliance_drift_episodes: int = _key(500, "episodes", "int", minimum=1, maximum=MAX_EPISODES)
    compliance_trust_learning_rate: float = _key(0.05, "per followed step", "rate")
    # About the median step reward of random recommendations (-1.3): following "pays off" when it beats that.
    # Only compared with rewards, so any finite number (no upper bound needed).
    compliance_trust_reward_threshold: float = _key(-1.0, "reward per step", "finite")
    baseline: str | Callable = _key("paper", "", "baseline")
    # The paper gives no value. An impatient driver (changes below ~2/3 of the limit) drifts into the queued
    # right-turn lanes now and then, which is what a recommender can prevent.
    baseline_congestion_speed_kmh: float = _key(35.0, "km/h", "positive", maximum=MAX_SPEED_KMH)
    mobil_gain_threshold_kmh: float = _key(5.0, "km/h", "non_negative", maximum=MAX_SPEED_KMH)
    lane_change_duration: float = _key(2.0, "s", "positive", maximum=MAX_LANE_CHANGE_S)
    safety_check: bool = _key(True, "", "bool")
    safety_min_gap: float = _key(2.0, "m", "non_negative", maximum=MAX_GAP)
    safety_max_follower_deceleration: float = _key(4.0, "m/s^2", "non_negative", maximum=MAX_ACCELERATION)
    virtual_distance: float = _key(100.0, "m", "positive", maximum=MAX_LENGTH)
    # Reward
    speed_weight: float = _key(0.1, "per m/s", "non_negative", maximum=MAX_WEIGHT)
    lane_change_weight: float = _key(1.0, "per change", "non_negative", maximum=MAX_WEIGHT)
    safety_weight: float = _key(0.5, "per vehicle", "non_negative", maximum=MAX_WEIGHT)
    missed_lane_change_weight: float = _key(1.0, "per step", "non_negative", maximum=MAX_WEIGHT)
    no_congestion_speed_kmh: float = _key(40.0, "km/h", "non_negative", maximum=MAX_SPEED_KMH)
    min_speed_advantage: float = _key(1.0, "m/s", "non_negative", maximum=MAX_SPEED_DIFFERENCE)
    safety_time_headway: float = _key(1.5, "s", "positive", maximum=MAX_DURATION_S)
    crash_penalty: float = _key(10.0, "", "non_negative", maximum=MAX_WEIGHT)
    # Rendering (see renderer.py)
    screen_width: int = _key(900, "px", "int", minimum=1, maximum=MAX_SCREEN_PX)
    screen_height: int = _key(200, "px", "int", minimum=1, maximum=MAX_SCREEN_PX)

    def __post_init__(self) -> None:
        for spec in dataclasses.fields(self):
            value = checked(spec.name, getattr(self, spec.name), spec.metadata)
            object.__setattr__(self, spec.name, value)
        self._check_relations()

    @classmethod
    def from_dict(cls, overrides: Mapping[str, Any] | None = None, base: LaneChangeConfig | None = None) -> Any:
        """A config from overrides of ``base`` (the defaults by default).

        :param overrides: {key: value}
        :param base: the config to update
        :return: the new config
        :raises ValueError: on an unknown key or a bad value, saying what to change
        """
        overrides = dict(overrides or {})
        unknown = sorted(set(overrides) - set(cls.names()))
        if unknown:
            raise ValueError(
                f"Unknown LaneChangeEnv config keys {unknown}. Use only keys of LaneChangeConfig "
                f"(see the README, section LaneChange-v0): {sorted(cls.names())}."
            )
        return dataclasses.replace(base or cls(), **overrides)

    @classmethod
    def names(cls) -> tuple[str, ...]:
        """All config keys (also on the class; an instance's ``keys()`` is the mapping's view of them)."""
        return tuple(spec.name for spec in dataclasses.fields(cls))

    @classmethod
    def units(cls) -> dict[str, str]:
        """The unit of every key ("" for dimensionless ones)."""
        return {spec.name: spec.metadata["unit"] for spec in dataclasses.fields(cls)}

    def as_dict(self) -> dict[str, Any]:
        """The config as a plain dict of key -> value."""
        return {key: getattr(self, key) for key in _KEYS}

    def __getitem__(self, key: str) -> Any:
        if key not in _KEYS:
            raise KeyError(f"No LaneChangeEnv config key {key!r}; the keys are {sorted(_KEYS)}.")
        return getattr(self, key)

    def __iter__(self) -> Iterator[str]:
        return iter(_KEYS)

    def __len__(self) -> int:
        return len(_KEYS)

    def __contains__(self, key: object) -> bool:
        return key in _KEYS

    def __eq__(self, other: object) -> bool:
        # Equal to any mapping of the same items (a dict too), as the Mapping it is; the dataclass's own __eq__
        # would only compare configs.
        if not isinstance(other, Mapping):
            return NotImplemented
        return self.as_dict() == dict(other.items())

    @property
    def speed_limit(self) -> float:
        """Speed limit [m/s]."""
        return self.speed_limit_kmh * KMH

    @property
    def decision_period(self) -> float:
        """Simulated time of one decision [s]."""
        return 1.0 / self.policy_frequency

    @property
    def frames_per_decision(self) -> int:
        """Simulation frames per decision."""
        return self.simulation_frequency // self.policy_frequency

    def layout(self) -> RoadLayout:
        """The road as the decision logic sees it."""
        return RoadLayout(
            n_lanes=self.lanes_count,
            lane_width=self.lane_width,
            road_length=self.road_length,
            solid_zone_length=self.solid_zone_length,
            speed_limit=self.speed_limit,
            right_turn_lanes=self.right_turn_lanes,
            lane_change_duration=self.lane_change_duration,
        )

    def reward_weights(self) -> RewardWeights:
        """The weights and thresholds of the reward."""
        return RewardWeights(
            speed_weight=self.speed_weight,
            lane_change_weight=self.lane_change_weight,
            safety_weight=self.safety_weight,
            missed_lane_change_weight=self.missed_lane_change_weight,
            desired_speed=self.speed_limit,
            no_congestion_speed=self.no_congestion_speed_kmh * KMH,
            min_speed_advantage=self.min_speed_advantage,
            safety_time_headway=self.safety_time_headway,
            crash_penalty=self.crash_penalty,
        )

    def _check_relations(self) -> None:
        if self.right_turn_lanes >= self.lanes_count:
            raise ValueError(
                f"right_turn_lanes ({self.right_turn_lanes}) must be below lanes_count ({self.lanes_count}): "
                "the ego goes straight and needs a straight lane."
            )
        if self.simulation_frequency % self.policy_frequency:
            raise ValueError(
                f"simulation_frequency ({self.simulation_frequency}) must be a multiple of policy_frequency "
                f"({self.policy_frequency}), so that each decision lasts a whole number of frames."
            )
        solid_start = self.road_length - self.solid_zone_length
        if self.solid_zone_length >= self.road_length:
            raise ValueError(
                f"solid_zone_length ({self.solid_zone_length} m) must be shorter than road_length "
                f"({self.road_length} m)."
            )
        if not self.merge_zone_start < self.merge_zone_end < solid_start:
            raise ValueError(
                "Need 0 <= merge_zone_start < merge_zone_end < road_length - solid_zone_length, got "
                f"{self.merge_zone_start}, {self.merge_zone_end}, {solid_start}: the merge must end before the "
                "solid-line zone."
            )
        placed = len(self.fixed_vehicles) + self.random_vehicles_count + len(self.initial_entrance_positions)
        placed += self.blocked_lane_probability > 0
        if placed > self.max_vehicles:
            raise ValueError(
                f"max_vehicles ({self.max_vehicles}, the ego not counted) is below the {placed} vehicles placed at "
                "reset (fixed_vehicles, random_vehicles_count, initial_entrance_positions and the stopped vehicle of "
                "blocked_lane_probability > 0): raise it or place fewer."
            )
        if self.slow_vehicles_count > self.random_vehicles_count:
            raise ValueError(
                f"slow_vehicles_count ({self.slow_vehicles_count}) counts slow vehicles among the random ones, but "
                f"random_vehicles_count is {self.random_vehicles_count}: raise random_vehicles_count or lower "
                "slow_vehicles_count."
            )
        self._check_situations(solid_start)
        for position in self.initial_entrance_positions:
            if not -self.entrance_upstream_length <= position < self.merge_zone_end:
                raise ValueError(
                    f"initial_entrance_positions entry {position!r} must lie on the entrance, in "
                    f"[-entrance_upstream_length, merge_zone_end) = [{-self.entrance_upstream_length}, "
                    f"{self.merge_zone_end}) m."
                )
        for entry in self.fixed_vehicles:
            x, lane, _ = entry
            if not -self.entrance_upstream_length <= x < self.road_length or not 0 <= lane < self.lanes_count:
                raise ValueError(
                    f"fixed_vehicles entry {list(entry)} must be [position in [-entrance_upstream_length, "
                    f"road_length) = [{-self.entrance_upstream_length}, {self.road_length}) m, lane in "
                    f"0..{self.lanes_count - 1}, destination {STRAIGHT} (straight) or {RIGHT_TURN} (right)]."
                )
            if lane in self.ego_start_lanes and abs(x) < VEHICLE_LENGTH:
                raise ValueError(
                    f"fixed_vehicles entry {list(entry)} overlaps the ego, which starts at x = 0 m in lane {lane} "
                    f"(ego_start_lanes {list(self.ego_start_lanes)}): keep it at least {VEHICLE_LENGTH} m (a vehicle "
                    "length) away."
                )

    def _check_situations(self, solid_start: float) -> None:
        for lane in self.ego_start_lanes:
            if not 0 <= lane < self.lanes_count:
                raise ValueError(
                    f"ego_start_lanes entry {lane} must be a freeway lane, 0..{self.lanes_count - 1} (0 the leftmost)."
                )
        zone = self.blocked_zone
        if len(zone) != 2 or not VEHICLE_LENGTH <= zone[0] <= zone[1] < solid_start:
            raise ValueError(
                f"blocked_zone {list(zone)} must be [start, end] with {VEHICLE_LENGTH} <= start <= end < "
                f"road_length - solid_zone_length = {solid_start} m: the stopped vehicle stands ahead of the ego's "
                "start and before the solid-line zone."
            )


_KEYS = LaneChangeConfig.names()

#: The defaults of LaneChangeSituations-v0 (the same env, these keys changed): per episode, the ego's start lane,
#: its destination, a stopped vehicle and a flooded on-ramp, all observed. Chosen on validation episodes by
#: ``benchmarks/scenario_selection.py`` (its candidate "situations_crash"; provisional, see docs/situations.md).
SITUATIONS_DEFAULTS: dict[str, Any] = {
    "ego_start_lanes": (0, 1, 2, 3),
    "ego_right_turn_probability": 0.5,
    "missed_route_penalty": 90.0,
    "blocked_lane_probability": 0.5,
    "blocked_zone": (80.0, 200.0),
    "entrance_flood_probability": 0.3,
    "entrance_flood_right_turn_probability": 0.1,
    "situation_observation": True,
    "max_vehicles": 25,
    # More than any trip costs: the time limit at a standstill (0.1 x 15.3 m/s x 120 s = 183) plus the detour (90),
    # so that no crash is cheaper than driving on. At LaneChange-v0's 10 a crash cost less than the average drive
    # here (-19 against -66 with the best rule) and the simulator's rollout planner crashed on purpose.
    "crash_penalty": 275.0,
}
#: The base configs of the registered scenarios (constructor argument ``scenario``).
SCENARIOS = ("paper", "situations")


def scenario_config(scenario: str) -> LaneChangeConfig:
    """The defaults of a registered scenario: ``"paper"`` (LaneChange-v0) or ``"situations"``.

    :param scenario: one of :data:`SCENARIOS`
    :return: its config
    :raises ValueError: for another name
    """
    if scenario == "paper":
        return LaneChangeConfig()
    if scenario == "situations":
        return LaneChangeConfig(**SITUATIONS_DEFAULTS)
    raise ValueError(f"scenario must be one of {SCENARIOS} (LaneChange-v0, LaneChangeSituations-v0), got {scenario!r}.")
