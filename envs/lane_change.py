"""The lane-change environment of the paper on a highway-env road: a partially compliant human drives the ego.

The road, the vehicles and the rendering are highway-env's (``Road``, ``StraightLane``, ``Obstacle``,
kinematic ``Vehicle`` objects, ``EnvViewer``). The traffic is stepped by a vectorized version of highway-env's
vehicle models (IDM longitudinal control, the same lateral controller gains and kinematic bicycle model) over
numpy arrays of all vehicles, because highway-env's per-vehicle neighbour searches, closest-lane searches and
pairwise polygon collision checks dominate its run time. The decision logic lives in
:mod:`sb3_adherence.envs.lane_change_logic` and sees only :class:`TrafficSnapshot` objects.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pygame
from gymnasium import spaces
from highway_env.envs.common.abstract import AbstractEnv
from highway_env.envs.common.graphics import EnvViewer
from highway_env.road.lane import LineType, StraightLane
from highway_env.road.road import Road, RoadNetwork
from highway_env.vehicle.kinematics import Vehicle
from highway_env.vehicle.objects import Obstacle

from sb3_adherence.compliance import SimulatedDriver
from sb3_adherence.contract import check_action
from sb3_adherence.envs.lane_change_logic import (
    ENTRANCE_LANE,
    KEEP,
    LEFT,
    N_ACTIONS,
    OBSERVATION_SIZE,
    RIGHT,
    RIGHT_TURN,
    STRAIGHT,
    VEHICLE_LENGTH,
    BaselineDriver,
    RewardWeights,
    RoadLayout,
    TrafficSnapshot,
    gap_is_safe,
    idm_acceleration,
    lane_change_allowed,
    mask_action,
    mobil_baseline,
    observation,
    paper_baseline,
    reward_components,
)

KMH = 1.0 / 3.6
VEHICLE_WIDTH = 2.0  # [m], highway-env's Vehicle.WIDTH
# Lateral controller gains of highway-env's ControlledVehicle.
KP_LATERAL = 1.0 / 0.6
KP_HEADING = 1.0 / 0.2
MAX_STEERING = np.pi / 3
# Where traffic is removed after the stop line (it has turned or crossed the intersection) [m].
EXIT_DISTANCE = 40.0

EGO_COLOR = (50, 200, 0)
STRAIGHT_COLOR = (100, 200, 255)
RIGHT_TURN_COLOR = (255, 170, 0)
RECOMMENDED_ARROW_COLOR = (255, 0, 255)
EXECUTED_ARROW_COLOR = (0, 255, 255)

# Config keys whose values must be positive numbers.
_POSITIVE_KEYS = (
    "simulation_frequency",
    "road_length",
    "lane_width",
    "speed_limit_kmh",
    "solid_zone_length",
    "entrance_upstream_length",
    "entrance_speed_kmh",
    "entrance_headway_s",
    "turn_speed_kmh",
    "time_limit_s",
    "virtual_distance",
    "lane_change_duration",
    "baseline_congestion_speed_kmh",
    "traffic_give_up_time_s",
    "safety_time_headway",
)
_NON_NEGATIVE_KEYS = (
    "turn_slowdown_distance",
    "random_vehicles_count",
    "merge_zone_start",
    "safety_min_gap",
    "safety_max_follower_deceleration",
    "traffic_min_gap",
    "mobil_gain_threshold_kmh",
    "traffic_lane_change_gain",
    "speed_weight",
    "lane_change_weight",
    "safety_weight",
    "missed_lane_change_weight",
    "no_congestion_speed_kmh",
    "min_speed_advantage",
    "crash_penalty",
)
_PROBABILITY_KEYS = (
    "theta",
    "gap_search_speed_factor",
    "entrance_right_turn_probability",
    "freeway_right_turn_probability",
)


class LaneChangeEnv(AbstractEnv):
    """A 4-lane city freeway with a left entrance and a right-turn intersection; the agent recommends lane changes.

    Actions: 0 = left, 1 = keep, 2 = right (a recommendation). The simulated human executes it with probability
    ``theta``, otherwise its baseline choice (``executed_action``); the vehicle keeps its lane instead of an
    impossible change (``action_masked``) or one the safety module refuses (``safety_refused``), reported as
    ``applied_action``. See the README (LaneChange-v0) for the scenario, the observation, the reward and the
    info keys.

    :param config: overrides of :meth:`default_config`
    :param render_mode: None, "rgb_array" or "human"
    :param theta: the human's compliance (overrides ``config["theta"]``)
    :param baseline: the human's own policy: "paper", "mobil", or a callable
        ``(TrafficSnapshot, RoadLayout) -> probabilities over (left, keep, right)``
        (overrides ``config["baseline"]``)
    """

    def __init__(
        self,
        config: dict | None = None,
        render_mode: str | None = None,
        theta: float | None = None,
        baseline: str | BaselineDriver | None = None,
    ) -> None:
        config = dict(config or {})
        if theta is not None:
            config["theta"] = theta
        if baseline is not None:
            config["baseline"] = baseline
        self.driver: SimulatedDriver | None = None
        super().__init__(config=config, render_mode=render_mode)

    @classmethod
    def default_config(cls) -> dict:
        """All tunables, with their defaults (documented in the README, section LaneChange-v0)."""
        config = super().default_config()
        for unused in ("observation", "action", "other_vehicles_type", "manual_control"):
            config.pop(unused)
        config.update(
            {
                "simulation_frequency": 10,
                "policy_frequency": 1,
                "screen_width": 900,
                "screen_height": 200,
                "scaling": 3.0,
                "centering_position": [0.4, 0.5],
                "neighbour_vehicles_connected_lanes": True,
                # Road
                "road_length": 300.0,
                "lanes_count": 4,
                "lane_width": 3.5,
                "speed_limit_kmh": 55.0,
                "solid_zone_length": 45.0,
                "right_turn_lanes": 2,
                "entrance_upstream_length": 100.0,
                "merge_zone_start": 20.0,
                "merge_zone_end": 110.0,
                # Traffic
                "entrance_speed_kmh": 20.0,
                "entrance_headway_s": 1.5,
                "entrance_right_turn_probability": 0.8,
                "initial_entrance_positions": [-20.0, 10.0, 30.0, 50.0, 70.0, 90.0, 105.0],
                "fixed_vehicles": [
                    [25.0, 0, RIGHT_TURN],
                    [60.0, 0, RIGHT_TURN],
                    [110.0, 0, STRAIGHT],
                    [150.0, 0, RIGHT_TURN],
                    [35.0, 1, STRAIGHT],
                    [90.0, 1, STRAIGHT],
                    [150.0, 1, RIGHT_TURN],
                    [200.0, 1, STRAIGHT],
                    [200.0, 2, RIGHT_TURN],
                    [240.0, 2, RIGHT_TURN],
                    [230.0, 3, RIGHT_TURN],
                ],
                "random_vehicles_count": 6,
                "freeway_right_turn_probability": 0.5,
                "max_vehicles": 24,
                "turn_speed_kmh": 10.0,
                "turn_slowdown_distance": 100.0,
                "traffic_min_gap": 1.0,
                "traffic_lane_change_gain": 0.5,
                "traffic_give_up_time_s": 10.0,
                "gap_search_speed_factor": 0.35,
                # Ego and human
                "time_limit_s": 120.0,
                "theta": 0.5,
                "baseline": "paper",
                # The paper gives no value. An impatient driver (changes below ~2/3 of the limit) drifts into the
                # queued right-turn lanes now and then, which is what a recommender can prevent.
                "baseline_congestion_speed_kmh": 35.0,
                "mobil_gain_threshold_kmh": 5.0,
                "lane_change_duration": 2.0,
                "safety_check": True,
                "safety_min_gap": 2.0,
                "safety_max_follower_deceleration": 4.0,
                "virtual_distance": 100.0,
                # Reward
                "speed_weight": 0.1,
                "lane_change_weight": 1.0,
                "safety_weight": 0.5,
                "missed_lane_change_weight": 1.0,
                "no_congestion_speed_kmh": 40.0,
                "min_speed_advantage": 1.0,
                "safety_time_headway": 1.5,
                "crash_penalty": 10.0,
            }
        )
        return config

    def configure(self, config: dict | None) -> None:
        """Update the config after checking it.

        :param config: overrides of :meth:`default_config`
        :raises ValueError: on an unknown key or a bad value, saying what to change
        """
        if not config:
            return
        unknown = sorted(set(config) - set(self.default_config()))
        if unknown:
            raise ValueError(
                f"Unknown LaneChangeEnv config keys {unknown}. Use only keys of LaneChangeEnv.default_config() "
                f"(see the README, section LaneChange-v0): {sorted(self.default_config())}."
            )
        merged = {**self.config, **config}
        _validate_config(merged)
        self.config.update(config)

    # ----------------------------------------------------------------- spaces, scene
    def define_spaces(self) -> None:
        """Paper's state (see :func:`observation`) and Discrete(3) recommendations."""
        self.observation_space = spaces.Box(-2.0, 2.0, shape=(OBSERVATION_SIZE,), dtype=np.float32)
        self.action_space = spaces.Discrete(N_ACTIONS)

    @property
    def layout(self) -> RoadLayout:
        """The road as the decision logic sees it."""
        return self._layout

    def _lane_y(self, lane: int | np.ndarray) -> float | np.ndarray:
        # Lateral position of a lane centre: the entrance lane at y = 0, freeway lane k at (k + 1) widths.
        return (np.asarray(lane) + 1) * self.config["lane_width"]

    def _make_road(self) -> None:
        cfg = self.config
        width, n_lanes = cfg["lane_width"], cfg["lanes_count"]
        start = -cfg["entrance_upstream_length"]
        solid_start = cfg["road_length"] - cfg["solid_zone_length"]
        stop = cfg["road_length"]
        limit = cfg["speed_limit_kmh"] * KMH
        c, s, n = LineType.CONTINUOUS_LINE, LineType.STRIPED, LineType.NONE
        network = RoadNetwork()
        for lane in range(n_lanes):
            y = self._lane_y(lane)
            left = c if lane == 0 else n
            right = c if lane == n_lanes - 1 else s
            for x0, x1, nodes, lines in (
                (start, cfg["merge_zone_start"], ("a", "b"), [left, right]),
                (cfg["merge_zone_start"], cfg["merge_zone_end"], ("b", "c"), [s if lane == 0 else n, right]),
                (cfg["merge_zone_end"], solid_start, ("c", "d"), [left, right]),
                (solid_start, stop + EXIT_DISTANCE, ("d", "e"), [left, c]),
            ):
                network.add_lane(
                    *nodes, StraightLane([x0, y], [x1, y], width=width, line_types=lines, speed_limit=limit)
                )
        entrance_speed = cfg["entrance_speed_kmh"] * KMH
        network.add_lane(
            "j",
            "k",
            StraightLane(
                [start, 0.0],
                [cfg["merge_zone_start"], 0.0],
                width=width,
                line_types=[c, c],
                forbidden=True,
                speed_limit=entrance_speed,
            ),
        )
        network.add_lane(
            "k",
            "c",
            StraightLane(
                [cfg["merge_zone_start"], 0.0],
                [cfg["merge_zone_end"], 0.0],
                width=width,
                line_types=[c, n],
                forbidden=True,
                speed_limit=entrance_speed,
            ),
        )
        self.road = Road(
            network=network,
            np_random=self.np_random,
            record_history=cfg["show_trajectories"],
            neighbour_vehicles_connected_lanes=True,
        )
        self.road.objects.append(Obstacle(self.road, [cfg["merge_zone_end"], 0.0]))

    def _reset(self) -> None:
        cfg = self.config
        self._layout = RoadLayout(
            n_lanes=cfg["lanes_count"],
            lane_width=cfg["lane_width"],
            road_length=cfg["road_length"],
            solid_zone_length=cfg["solid_zone_length"],
            speed_limit=cfg["speed_limit_kmh"] * KMH,
            right_turn_lanes=cfg["right_turn_lanes"],
        )
        self._weights = RewardWeights(
            speed_weight=cfg["speed_weight"],
            lane_change_weight=cfg["lane_change_weight"],
            safety_weight=cfg["safety_weight"],
            missed_lane_change_weight=cfg["missed_lane_change_weight"],
            desired_speed=self._layout.speed_limit,
            no_congestion_speed=cfg["no_congestion_speed_kmh"] * KMH,
            min_speed_advantage=cfg["min_speed_advantage"],
            safety_time_headway=cfg["safety_time_headway"],
            crash_penalty=cfg["crash_penalty"],
        )
        self._baseline = _baseline_driver(cfg)
        self._make_road()
        capacity = cfg["max_vehicles"] + 1
        self._active = np.zeros(capacity, dtype=bool)
        self._x = np.zeros(capacity)
        self._y = np.zeros(capacity)
        self._speed = np.zeros(capacity)
        self._heading = np.zeros(capacity)
        self._target_lane = np.zeros(capacity, dtype=np.int64)
        self._destination = np.zeros(capacity, dtype=np.int64)
        self._cruise_speed = np.zeros(capacity)
        self._crashed = np.zeros(capacity, dtype=bool)
        self._waiting_time = np.zeros(capacity)
        self._objects: list[Vehicle | None] = [None] * capacity
        self.road.vehicles = []

        limit = self._layout.speed_limit
        self._spawn(0.0, 0, STRAIGHT, 0.8 * limit, limit, EGO_COLOR)
        self.vehicle = self._objects[0]
        placed = [(float(x), int(lane), int(dest)) for x, lane, dest in cfg["fixed_vehicles"]]
        for _ in range(cfg["random_vehicles_count"]):
            # Random positions that keep a 15 m spacing to the vehicles already in the lane (10 tries).
            for _try in range(10):
                x = float(self.np_random.uniform(-60.0, cfg["road_length"] - 20.0))
                lane = int(self.np_random.integers(cfg["lanes_count"]))
                if all(abs(x - px) > 15.0 for px, pl, _ in placed + [(0.0, 0, 0)] if pl == lane):
                    dest = RIGHT_TURN if self.np_random.random() < cfg["freeway_right_turn_probability"] else STRAIGHT
                    placed.append((x, lane, dest))
                    break
        for x, lane, dest in placed:
            cruise = limit * float(self.np_random.uniform(0.9, 1.0))
            self._spawn(x, lane, dest, 0.7 * cruise, cruise)
        for x in cfg["initial_entrance_positions"]:
            self._spawn_entrance(float(x))
        self._next_entrance_time = float(cfg["entrance_headway_s"] * self.np_random.uniform(0.5, 1.5))

        self._start_position = 0.0
        self._lane_changes = 0
        self._episode_components = dict.fromkeys(("speed", "lane_change", "safety", "missed_lane_change"), 0.0)
        self._last_arrows: tuple[int, int] | None = None

    def _spawn(
        self,
        x: float,
        lane: int,
        destination: int,
        speed: float,
        cruise: float,
        color: tuple[int, int, int] | None = None,
    ) -> bool:
        free = np.flatnonzero(~self._active)
        if free.size == 0:
            return False
        slot = int(free[0])
        y = float(self._lane_y(lane))
        self._active[slot] = True
        self._x[slot], self._y[slot], self._speed[slot], self._heading[slot] = x, y, speed, 0.0
        self._target_lane[slot], self._destination[slot] = lane, destination
        self._cruise_speed[slot], self._crashed[slot], self._waiting_time[slot] = cruise, False, 0.0
        vehicle = Vehicle(self.road, [x, y], 0.0, speed)
        vehicle.color = color or (RIGHT_TURN_COLOR if destination == RIGHT_TURN else STRAIGHT_COLOR)
        self._objects[slot] = vehicle
        self.road.vehicles.append(vehicle)
        return True

    def _spawn_entrance(self, x: float) -> bool:
        dest = RIGHT_TURN if self.np_random.random() < self.config["entrance_right_turn_probability"] else STRAIGHT
        cruise = self._layout.speed_limit * float(self.np_random.uniform(0.9, 1.0))
        return self._spawn(x, ENTRANCE_LANE, dest, self.config["entrance_speed_kmh"] * KMH, cruise)

    def _remove(self, slot: int) -> None:
        self._active[slot] = False
        self.road.vehicles.remove(self._objects[slot])
        self._objects[slot] = None

    # ----------------------------------------------------------------- snapshot
    def _lanes(self) -> np.ndarray:
        lanes = np.rint(self._y / self.config["lane_width"]).astype(np.int64) - 1
        return np.clip(lanes, ENTRANCE_LANE, self.config["lanes_count"] - 1)

    def snapshot(self) -> TrafficSnapshot:
        """The plain state of the active vehicles, the ego first.

        :return: the snapshot the decision logic works on
        """
        slots = np.flatnonzero(self._active)
        lanes = self._lanes()
        offset = (self._y[0] - self._lane_y(lanes[0])) / self.config["lane_width"]
        changing = bool(self._target_lane[0] != lanes[0] or abs(offset) > 0.15)
        return TrafficSnapshot(
            positions=self._x[slots].copy(),
            speeds=self._speed[slots].copy(),
            lanes=lanes[slots],
            destinations=self._destination[slots].copy(),
            ego_lateral_offset=float(offset),
            ego_changing_lane=changing,
            target_lanes=self._target_lane[slots].copy(),
        )

    def baseline_probs(self, snapshot: TrafficSnapshot | None = None) -> np.ndarray:
        """The human's own distribution over (left, keep, right) at a state (the current one by default).

        :param snapshot: the state
        :return: probabilities
        """
        return np.asarray(self._baseline(snapshot or self.snapshot(), self._layout), dtype=np.float64)

    def _outcome(self, action: int, decision: TrafficSnapshot, allowed: tuple[bool, bool]) -> tuple[int, bool, bool]:
        """What the ego really does when the driver chooses ``action``.

        Keep instead of a change the road does not allow (masked) or the safety module refuses.

        :param action: the driver's choice
        :param decision: the state at the decision
        :param allowed: (left allowed, right allowed) by the road
        :return: (executed action, masked, refused by the safety module)
        """
        executed, masked = mask_action(action, allowed)
        if executed == KEEP or not self.config["safety_check"]:
            return executed, masked, False
        target = decision.ego_lane + (1 if executed == RIGHT else -1)
        cfg = self.config
        limits = (cfg["safety_min_gap"], cfg["safety_max_follower_deceleration"])
        safe = gap_is_safe(decision, 0, target, self._layout.speed_limit, *limits)
        return (executed, False, False) if safe else (KEEP, False, True)

    # ----------------------------------------------------------------- gym API
    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        """Start an episode; the seed fixes the traffic and the human's draws.

        :param seed: the seed
        :param options: ``{"config": {...}}`` updates the config first
        :return: observation and info
        """
        gym.Env.reset(self, seed=seed)
        if options and "config" in options:
            self.configure(options["config"])
        self.update_metadata()
        self.time = self.steps = 0
        self.done = False
        self._reset()
        if self.driver is None or self.driver.theta != self.config["theta"]:
            self.driver = SimulatedDriver(self.config["theta"], N_ACTIONS)
        if seed is not None or self.driver.baseline_action is None:
            self.driver.seed(seed)
        snapshot = self.snapshot()
        self.driver.observe(self.baseline_probs(snapshot))
        info = {"baseline_probs": self.driver.baseline_probs.copy(), "baseline_action": self.driver.baseline_action}
        if self.render_mode == "human":
            self.render()
        return observation(snapshot, self._layout, self.config["virtual_distance"]), info

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict]:
        """Let the human respond to the recommended lane change and simulate one decision period.

        :param action: the recommendation, 0 = left, 1 = keep, 2 = right
        :return: observation, reward, terminated, truncated, info (see the README)
        """
        recommended = check_action(action, N_ACTIONS, "The recommended lane change (0 left, 1 keep, 2 right)")
        cfg = self.config
        # The human's action is ``executed``; the road or the safety module may turn a change into keep, which
        # makes that override part of the dynamics of the executed action (so Q is learnt for every action).
        executed = self.driver.respond(recommended)
        decision = self.snapshot()
        allowed = lane_change_allowed(decision, self._layout, cfg["lane_change_duration"])
        applied, masked, refused = self._outcome(executed, decision, allowed)
        if applied != KEEP:
            self._target_lane[0] = decision.ego_lane + (1 if applied == RIGHT else -1)
            self._lane_changes += 1

        self._traffic_decisions()
        self._simulate()
        self.time += 1.0 / cfg["policy_frequency"]

        result = self.snapshot()
        crashed = bool(self._crashed[0])
        components = reward_components(
            decision, applied, result, self._layout, self._weights, cfg["lane_change_duration"], crashed
        )
        for key, value in components.items():
            self._episode_components[key] += value
        reward = float(sum(components.values()))
        terminated = crashed or result.ego_position >= cfg["road_length"]
        truncated = not terminated and self.time >= cfg["time_limit_s"] - 1e-9

        info: dict[str, Any] = {
            "applied_action": applied,
            "action_masked": masked,
            "allowed_actions": np.array([allowed[0], True, allowed[1]]),
            "safety_refused": refused,
            "reward_components": components,
            "speed_kmh": result.ego_speed * 3.6,
            "lane": result.ego_lane,
            "position": result.ego_position,
            "time": self.time,
            "crashed": crashed,
        }
        info.update(self.driver.transition_info(recommended, executed, self.baseline_probs(result)))
        if terminated or truncated:
            travelled = result.ego_position - self._start_position
            reached = bool(result.ego_position >= cfg["road_length"])
            info.update(
                # A crashed or timed-out drive has no travel time: a short crash must not count as a fast trip.
                travel_time=self.time if reached else float("nan"),
                average_speed_kmh=3.6 * travelled / self.time,
                lane_changes=self._lane_changes,
                reached_stop_line=reached,
                missed_route=result.ego_lane not in self._layout.destination_lanes(STRAIGHT),
                episode_reward_components=dict(self._episode_components),
            )
        self._last_arrows = (recommended, executed)
        if self.render_mode == "human":
            self.render()
        return observation(result, self._layout, cfg["virtual_distance"]), reward, terminated, truncated, info

    # ----------------------------------------------------------------- traffic
    def _traffic_decisions(self) -> None:
        """Once per decision period: spawn from the entrance, remove exited traffic, decide traffic lane changes."""
        cfg = self.config
        for slot in np.flatnonzero(self._active[1:] & (self._x[1:] > cfg["road_length"] + EXIT_DISTANCE)) + 1:
            self._remove(int(slot))
        if self.time >= self._next_entrance_time:
            spawn_x = -cfg["entrance_upstream_length"]
            lanes = self._lanes()
            on_entrance = self._active & (lanes == ENTRANCE_LANE)
            if not np.any(on_entrance & (self._x < spawn_x + 2 * VEHICLE_LENGTH + 5.0)) and self._spawn_entrance(
                spawn_x
            ):
                self._next_entrance_time = self.time + cfg["entrance_headway_s"] * float(
                    self.np_random.uniform(0.5, 1.5)
                )

        snapshot_slots = np.flatnonzero(self._active)
        snapshot = self.snapshot()
        lanes = self._lanes()
        solid_start = self._layout.solid_zone_start
        for row, slot in enumerate(snapshot_slots):
            if slot == 0 or self._crashed[slot] or self._target_lane[slot] != lanes[slot]:
                continue
            x, lane = self._x[slot], int(lanes[slot])
            if x >= solid_start:
                continue
            wanted = self._layout.destination_lanes(int(self._destination[slot]))
            if lane != ENTRANCE_LANE and lane not in wanted and self._speed[slot] < 1.0 and x > solid_start - 15.0:
                # Stuck at the solid-line zone in a wrong lane: after a while the driver gives up its route,
                # which also breaks the deadlock of two neighbours waiting to swap lanes.
                self._waiting_time[slot] += 1.0 / cfg["policy_frequency"]
                if self._waiting_time[slot] > cfg["traffic_give_up_time_s"]:
                    self._destination[slot] = RIGHT_TURN if self._destination[slot] == STRAIGHT else STRAIGHT
                    self._objects[slot].color = RIGHT_TURN_COLOR if self._destination[slot] else STRAIGHT_COLOR
                    continue
            if lane == ENTRANCE_LANE:
                if not cfg["merge_zone_start"] <= x <= cfg["merge_zone_end"]:
                    continue
                options, mandatory = [0], True
            elif lane not in wanted:
                options, mandatory = [lane + (1 if lane < wanted[0] else -1)], True
            else:
                options, mandatory = [lane + d for d in (-1, 1) if lane + d in wanted], False
            for target in options:
                if mandatory:
                    ok = gap_is_safe(snapshot, row, target, self._cruise_speed[slot], cfg["traffic_min_gap"], 4.5)
                else:
                    gain = self._acceleration_in_lane(slot, target) - self._acceleration_in_lane(slot, lane)
                    ok = gain > cfg["traffic_lane_change_gain"] and gap_is_safe(
                        snapshot, row, target, self._cruise_speed[slot], cfg["safety_min_gap"], 2.0
                    )
                if ok:
                    self._target_lane[slot] = target
                    break

    def _acceleration_in_lane(self, slot: int, lane: int) -> float:
        lanes = self._lanes()
        ahead = self._active & (lanes == lane) & (self._x > self._x[slot])
        ahead[slot] = False
        if not ahead.any():
            return float(idm_acceleration(self._speed[slot], self._cruise_speed[slot], np.inf, 0.0))
        leader = np.flatnonzero(ahead)[np.argmin(self._x[ahead])]
        gap = self._x[leader] - self._x[slot] - VEHICLE_LENGTH
        return float(idm_acceleration(self._speed[slot], self._cruise_speed[slot], gap, self._speed[leader]))

    def _desired_speeds(self, lanes: np.ndarray, searching: np.ndarray) -> np.ndarray:
        cfg = self.config
        desired = self._cruise_speed.copy()
        desired[lanes == ENTRANCE_LANE] = np.minimum(desired[lanes == ENTRANCE_LANE], cfg["entrance_speed_kmh"] * KMH)
        turning = (self._destination == RIGHT_TURN) & (self._x > cfg["road_length"] - cfg["turn_slowdown_distance"])
        turning[0] = False
        desired[turning] = np.minimum(desired[turning], cfg["turn_speed_kmh"] * KMH)
        # Drivers who still have to reach their destination lanes slow down to look for a gap.
        desired[searching] *= cfg["gap_search_speed_factor"]
        return desired

    def _searching_lanes(self) -> np.ndarray:
        """Traffic still before the solid-line zone whose target lane is not one of its destination lanes."""
        first_right = self._layout.n_lanes - self._layout.right_turn_lanes
        searching = np.where(
            self._destination == RIGHT_TURN, self._target_lane < first_right, self._target_lane >= first_right
        )
        searching &= self._x < self._layout.solid_zone_start
        searching[0] = False  # the ego changes lanes only on the human's command
        return searching

    def _simulate(self, action: Any = None) -> None:
        """Advance all vehicles over one decision period (vectorized IDM, lateral control, bicycle model)."""
        cfg = self.config
        dt = 1.0 / cfg["simulation_frequency"]
        frames = int(cfg["simulation_frequency"] // cfg["policy_frequency"])
        solid_start = self._layout.solid_zone_start
        for _ in range(frames):
            slots = np.flatnonzero(self._active)
            x, y, v = self._x[slots], self._y[slots], self._speed[slots]
            all_lanes, searching = self._lanes(), self._searching_lanes()
            lanes = all_lanes[slots]
            targets = self._target_lane[slots]

            # Leaders: vehicles ahead in the own or target lane, or coming into it.
            dx = x[None, :] - x[:, None]
            related = (
                (lanes[None, :] == lanes[:, None])
                | (lanes[None, :] == targets[:, None])
                | (targets[None, :] == lanes[:, None])
            )
            related &= dx > 0.0
            gaps = np.where(related, dx - VEHICLE_LENGTH, np.inf)
            leader = np.argmin(gaps, axis=1)
            gap = gaps[np.arange(slots.size), leader]
            leader_speed = np.where(np.isfinite(gap), v[leader], 0.0)

            # Standing obstacles: the end of the entrance lane; the solid zone for traffic not in its lanes.
            on_entrance = (lanes == ENTRANCE_LANE) & (targets == ENTRANCE_LANE)
            entrance_gap = np.where(on_entrance, cfg["merge_zone_end"] - x - VEHICLE_LENGTH / 2, np.inf)
            zone_gap = np.where(searching[slots], solid_start - x - VEHICLE_LENGTH / 2, np.inf)
            obstacle_gap = np.minimum(entrance_gap, zone_gap)
            use_obstacle = obstacle_gap < gap
            gap = np.where(use_obstacle, obstacle_gap, gap)
            leader_speed = np.where(use_obstacle, 0.0, leader_speed)

            acceleration = idm_acceleration(v, self._desired_speeds(all_lanes, searching)[slots], gap, leader_speed)
            acceleration = np.clip(acceleration, -8.0, 3.0)
            crashed = self._crashed[slots]
            acceleration[crashed] = -v[crashed] / dt

            # highway-env's ControlledVehicle lateral controller and Vehicle kinematic bicycle model.
            heading = self._heading[slots]
            lateral_speed = KP_LATERAL * (self._lane_y(targets) - y)
            heading_ref = np.clip(np.arcsin(np.clip(lateral_speed / np.maximum(v, 1.0), -1, 1)), -np.pi / 4, np.pi / 4)
            heading_rate = KP_HEADING * (heading_ref - heading)
            steering = np.arcsin(np.clip(VEHICLE_LENGTH / 2 / np.maximum(v, 1.0) * heading_rate, -1, 1))
            steering = np.clip(steering, -MAX_STEERING, MAX_STEERING)
            steering[crashed] = 0.0
            beta = np.arctan(0.5 * np.tan(steering))
            self._x[slots] = x + v * np.cos(heading + beta) * dt
            self._y[slots] = y + v * np.sin(heading + beta) * dt
            self._heading[slots] = heading + v * np.sin(beta) / (VEHICLE_LENGTH / 2) * dt
            self._speed[slots] = np.maximum(v + acceleration * dt, 0.0)

            # Collisions of the ego (slot 0) only: overlapping bounding boxes on a straight road. Contacts between
            # traffic vehicles are not crashes here, or their wrecks would block a lane for the whole episode.
            x, y = self._x[slots], self._y[slots]
            hit = (np.abs(x - x[0]) < VEHICLE_LENGTH) & (np.abs(y - y[0]) < VEHICLE_WIDTH)
            hit[0] = False
            if hit.any():
                self._crashed[slots[hit]] = True
                self._crashed[0] = True
            self.steps += 1
            if self.render_mode == "human" and self.viewer is not None:
                self._sync_objects()
                self.viewer.display()

    # ----------------------------------------------------------------- rendering
    def _sync_objects(self) -> None:
        for slot in np.flatnonzero(self._active):
            vehicle = self._objects[slot]
            vehicle.position = np.array([self._x[slot], self._y[slot]])
            vehicle.heading, vehicle.speed = float(self._heading[slot]), float(self._speed[slot])
            vehicle.crashed = bool(self._crashed[slot])

    def render(self) -> np.ndarray | None:
        """Draw the road, the traffic (ego green, right-turners orange) and the last step's arrows.

        The magenta arrow (above the ego) is the recommendation, the cyan one (below) the executed action.

        :return: an RGB frame in "rgb_array" mode
        """
        if self.render_mode is None:
            gym.logger.warn('Call LaneChangeEnv(render_mode="rgb_array") or "human" to render.')
            return None
        if self.viewer is None:
            self.viewer = EnvViewer(self)
        self._sync_objects()
        self.viewer.display()
        surface = self.viewer.sim_surface
        stop = self.config["road_length"]
        top, bottom = self._lane_y(0) - self.config["lane_width"] / 2, self._lane_y(self.config["lanes_count"] - 1)
        pygame.draw.line(
            surface,
            (255, 255, 255),
            surface.vec2pix([stop, top]),
            surface.vec2pix([stop, bottom + self.config["lane_width"] / 2]),
            3,
        )
        if self._last_arrows is not None:
            for action, side, color in (
                (self._last_arrows[0], -1.2, RECOMMENDED_ARROW_COLOR),
                (self._last_arrows[1], 1.2, EXECUTED_ARROW_COLOR),
            ):
                self._draw_arrow(surface, action, side, color)
        if not self.viewer.offscreen:
            self.viewer.screen.blit(surface, (0, 0))
            pygame.display.flip()
            self.viewer.handle_events()
        if self.render_mode == "rgb_array":
            return self.viewer.get_image()
        return None

    def _draw_arrow(self, surface: Any, action: int, side: float, color: tuple[int, int, int]) -> None:
        # An arrow from the ego's front, pointing forward (keep) or toward the lane it names.
        lateral = {LEFT: -self.config["lane_width"], KEEP: 0.0, RIGHT: self.config["lane_width"]}[action]
        start = np.array([self._x[0] + VEHICLE_LENGTH / 2, self._y[0] + side])
        end = start + np.array([10.0, lateral])
        pygame.draw.line(surface, color, surface.vec2pix(start), surface.vec2pix(end), 4)
        direction = (end - start) / np.linalg.norm(end - start)
        normal = np.array([-direction[1], direction[0]])
        head = [end + direction * 2.0, end + normal * 1.5, end - normal * 1.5]
        pygame.draw.polygon(surface, color, [surface.vec2pix(p) for p in head])


def _baseline_driver(config: dict) -> BaselineDriver:
    """The configured baseline as a function of (snapshot, layout)."""
    baseline = config["baseline"]
    duration = config["lane_change_duration"]
    if callable(baseline):
        return baseline
    if baseline == "paper":
        congestion = config["baseline_congestion_speed_kmh"] * KMH
        return lambda snapshot, layout: paper_baseline(snapshot, layout, congestion, duration)
    if baseline == "mobil":
        threshold = config["mobil_gain_threshold_kmh"] * KMH
        return lambda snapshot, layout: mobil_baseline(snapshot, layout, threshold, duration)
    raise ValueError(f"Unknown baseline {baseline!r}: use 'paper', 'mobil' or a callable (snapshot, layout) -> probs.")


BASELINE_NAMES = ("paper", "mobil")


def _validate_config(config: dict) -> None:
    """Raise a ValueError naming the first bad value of a LaneChangeEnv config and what to use instead."""
    for key in _POSITIVE_KEYS + _NON_NEGATIVE_KEYS + _PROBABILITY_KEYS:
        value = config[key]
        if (
            isinstance(value, bool)
            or not isinstance(value, (int, float, np.integer, np.floating))
            or not np.isfinite(value)
        ):
            raise ValueError(f"Config key {key!r} must be a finite number, got {value!r}.")
        if key in _POSITIVE_KEYS and value <= 0:
            raise ValueError(f"Config key {key!r} must be positive, got {value!r}.")
        if key in _NON_NEGATIVE_KEYS and value < 0:
            raise ValueError(f"Config key {key!r} must be >= 0, got {value!r}.")
        if key in _PROBABILITY_KEYS and not 0 <= value <= 1:
            raise ValueError(f"Config key {key!r} must be a probability in [0, 1], got {value!r}.")
    integer_minimums = (
        ("lanes_count", 2),
        ("right_turn_lanes", 1),
        ("max_vehicles", 1),
        ("policy_frequency", 1),
        ("random_vehicles_count", 0),
    )
    for key, minimum in integer_minimums:
        if not isinstance(config[key], (int, np.integer)) or isinstance(config[key], bool) or config[key] < minimum:
            raise ValueError(f"Config key {key!r} must be an integer >= {minimum}, got {config[key]!r}.")
    if config["right_turn_lanes"] >= config["lanes_count"]:
        raise ValueError(
            f"right_turn_lanes ({config['right_turn_lanes']}) must be below lanes_count ({config['lanes_count']}): "
            "the ego goes straight and needs a straight lane."
        )
    if config["simulation_frequency"] % config["policy_frequency"]:
        raise ValueError(
            f"simulation_frequency ({config['simulation_frequency']}) must be a multiple of policy_frequency "
            f"({config['policy_frequency']}), so that each decision lasts a whole number of frames."
        )
    if (
        not 0
        <= config["merge_zone_start"]
        < config["merge_zone_end"]
        < config["road_length"] - config["solid_zone_length"]
    ):
        raise ValueError(
            "Need 0 <= merge_zone_start < merge_zone_end < road_length - solid_zone_length, got "
            f"{config['merge_zone_start']}, {config['merge_zone_end']}, "
            f"{config['road_length'] - config['solid_zone_length']}: the merge must end before the solid-line zone."
        )
    if config["solid_zone_length"] >= config["road_length"]:
        raise ValueError("solid_zone_length must be shorter than road_length.")
    if not callable(config["baseline"]) and config["baseline"] not in BASELINE_NAMES:
        raise ValueError(
            f"Config key 'baseline' is {config['baseline']!r}: use one of {BASELINE_NAMES} or a callable "
            "(TrafficSnapshot, RoadLayout) -> probabilities over (left, keep, right)."
        )
    placed = len(config["fixed_vehicles"]) + config["random_vehicles_count"] + len(config["initial_entrance_positions"])
    if placed > config["max_vehicles"]:
        raise ValueError(
            f"max_vehicles ({config['max_vehicles']}, the ego not counted) is below the {placed} vehicles placed at "
            "reset (fixed_vehicles, random_vehicles_count, initial_entrance_positions): raise it or place fewer."
        )
    for position in config["initial_entrance_positions"]:
        if not -config["entrance_upstream_length"] <= position < config["merge_zone_end"]:
            raise ValueError(
                f"initial_entrance_positions entry {position!r} must lie on the entrance, in "
                f"[-entrance_upstream_length, merge_zone_end) = [{-config['entrance_upstream_length']}, "
                f"{config['merge_zone_end']})."
            )
    for entry in config["fixed_vehicles"]:
        if (
            len(entry) != 3
            or not 0 <= int(entry[1]) < config["lanes_count"]
            or int(entry[2]) not in (STRAIGHT, RIGHT_TURN)
        ):
            raise ValueError(
                f"fixed_vehicles entry {entry!r} must be [position, lane in 0..{config['lanes_count'] - 1}, "
                f"destination {STRAIGHT} (straight) or {RIGHT_TURN} (right)]."
            )
