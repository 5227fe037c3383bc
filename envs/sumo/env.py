"""LaneChangeSumo-v0: LaneChange-v0's decision problem on CARLA's Town06 in SUMO, SUMO's driver model as the human.

The observation, the actions, the reward terms, the masking and safety rules and the info contract are
LaneChange-v0's, computed by its functions (:mod:`~sb3_adherence.envs.lane_change.logic`) on a
:class:`~sb3_adherence.envs.lane_change.logic.TrafficSnapshot` of the SUMO state; the human is LaneChange-v0's
(:func:`~sb3_adherence.envs.lane_change.human.lane_change_humans`, every compliance model). What differs: the
traffic is SUMO's (its car-following and lane-change models, the signal at the stop line), and the human's own
choice at a decision is what SUMO's lane-change model wants and could do there (config ``baseline="sumo"``, one-hot
``baseline_probs``). The ego never changes lanes on its own: SUMO executes the human's action through TraCI's
``changeLane``, respecting the others' gaps.

LaneChangeSumoSituations-v0 is the same env with LaneChangeSituations-v0's situations (``scenario="situations"``):
per episode the ego's start lane, its destination (its SUMO route), a stopped vehicle (a SUMO stop for the whole
episode) in a lane of the blocked zone and a flooded entrance, the situation in the observation and the detour in
the reward, as in LaneChangeSituations-v0.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from sb3_adherence.contract import SIMULATED_HUMAN, check_action, check_baseline_probs, info_values
from sb3_adherence.envs.lane_change.batch import baseline_driver
from sb3_adherence.envs.lane_change.config import KMH, MS_TO_KMH
from sb3_adherence.envs.lane_change.env import (
    _RenderModes,
    checked_seed,
    config_option,
    observation_space,
    updated_config,
)
from sb3_adherence.envs.lane_change.human import lane_change_humans, same_human
from sb3_adherence.envs.lane_change.logic import (
    KEEP,
    LANE_CHANGE_DONE_OFFSET,
    LEFT,
    N_ACTIONS,
    REWARD_TERMS,
    RIGHT,
    RIGHT_TURN,
    STRAIGHT,
    TrafficSnapshot,
    gap_is_safe,
    lane_change_allowed,
    mask_action,
    observation,
    reward_components,
    situation_observation,
)
from sb3_adherence.envs.sumo import town06
from sb3_adherence.envs.sumo.config import SUMO_BASELINE, sumo_config
from sb3_adherence.envs.sumo.simulation import SumoSimulation, sumo_options
from sb3_adherence.human.driver import SimulatedDriver

EGO_ID = "ego"
BLOCKED_ID = "blocked"  # the stopped vehicle of the blocked lane (config key blocked_lane_probability)
BLOCKED_STOP_S = 1e6  # [s] its stop's duration: the whole episode
EGO_START_SPEED_FACTOR = 0.8  # ego's speed at reset, times the limit (as LaneChange-v0's)
TRAFFIC_START_SPEED_FACTOR = 0.65  # placed traffic's speed at reset, times the limit
RANDOM_START_MIN, RANDOM_START_MARGIN = -60.0, 20.0  # [m] random vehicles start in [min, road_length - margin)
RANDOM_VEHICLE_SPACING = 15.0  # [m] smallest distance of a random vehicle to the others placed in its lane
RANDOM_PLACEMENT_TRIES = 10
ENTRANCE_HEADWAY_JITTER = (0.5, 1.5)  # entrance headways are entrance_headway_s times this uniform factor
# The ego has reached the stop line this close to it (SUMO stops a vehicle at a red light just before it) [m].
STOP_LINE_TOLERANCE = 1.0
SIGNAL_PROGRAM = "0"  # the program netconvert gave the signal at the stop line
# SUMO's default speed factor distribution (normal, clipped), drawn from the env's generator.
SPEED_FACTOR_MEAN, SPEED_FACTOR_DEVIATION, SPEED_FACTOR_RANGE = 1.0, 0.1, (0.2, 2.0)
SEED_BOUND = 2**31 - 1  # SUMO's --seed is an int
# TraCI's lane-change mode of the ego: no change of its own; a TraCI request respects the others' gaps (bits 8-9 =
# 2). SUMO still computes what its model wants (getLaneChangeState), which is the human's own choice.
EGO_LANE_CHANGE_MODE = 2 << 8
LCA_LEFT, LCA_RIGHT = 1 << 1, 1 << 2
LCA_BLOCKED = (3 << 9) | (3 << 11) | (1 << 14) | (1 << 15)  # blocked left/right by leader/follower, no space/speed


class LaneChangeSumoEnv(gym.Env):
    """The paper's scenario on Town06 in SUMO; the agent recommends lane changes (0 left, 1 keep, 2 right).

    See the module docstring and docs/sumo.md. The simulated human executes the recommendation with the
    compliance model's probability, otherwise its own choice (SUMO's lane-change model by default).

    :param config: LaneChange-v0's keys that apply on Town06 and the SUMO keys (:mod:`~.sumo.config`)
    :param render_mode: None, "rgb_array" or "human" (LaneChange-v0's renderer, drawn from SUMO's positions)
    :param theta: the human's compliance (overrides ``config["theta"]``)
    :param baseline: the human's own policy (overrides ``config["baseline"]``): "sumo", "paper", "mobil" or a
        callable
    :param scenario: whose defaults ``config`` overrides: ``"paper"`` (LaneChangeSumo-v0) or ``"situations"``
        (LaneChangeSumoSituations-v0, :data:`~.sumo.config.SUMO_SITUATIONS_DEFAULTS`)
    """

    metadata = {
        "render_modes": _RenderModes(["human", "rgb_array"]),
        "render_fps": 1,
        SIMULATED_HUMAN: "set its compliance with the config keys theta and compliance, e.g. "
        "gym.make('LaneChangeSumo-v0', theta=0.3, config={'compliance': 'contextual'}) (docs/sumo.md)",
    }

    def __init__(
        self,
        config: Mapping[str, Any] | None = None,
        render_mode: str | None = None,
        theta: float | None = None,
        baseline: Any = None,
        scenario: str = "paper",
    ) -> None:
        super().__init__()
        overrides = dict(config or {})
        if theta is not None:
            overrides["theta"] = theta
        if baseline is not None:
            overrides["baseline"] = baseline
        self._overrides, self._scenario = overrides, scenario
        self.config, self.sumo = sumo_config(overrides, scenario)
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode must be None, 'rgb_array' or 'human', got {render_mode!r}.")
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": self.config.policy_frequency}
        self.observation_space = observation_space(self.config)
        self.action_space = spaces.Discrete(N_ACTIONS)
        self.layout, self.weights = self.config.layout(), self.config.reward_weights()
        self.humans = lane_change_humans(self.config, 1)
        self._baseline = None if self.sumo.baseline == SUMO_BASELINE else baseline_driver(self.config)
        self._simulation = SumoSimulation(self.sumo.backend, self.sumo.gui)
        self._row = np.zeros(1, dtype=np.int64)
        self._routes: set[str] = set()
        self._destinations: dict[str, int] = {}
        # The episode's situation (config keys ego_start_lanes ... entrance_flood_*), drawn at reset.
        self._ego_destination, self._flooded = STRAIGHT, False
        self._block: tuple[float, int, int] | None = None  # the stopped vehicle: (position, lane, destination)
        self._snapshot: TrafficSnapshot | None = None
        self._observation = np.zeros(self.observation_space.shape, dtype=np.float32)
        self._episode_over = True
        self._renderer: Any = None
        self._last_actions: tuple[int, int, int] | None = None

    @property
    def driver(self) -> SimulatedDriver:
        """The simulated human (its compliance and random generator)."""
        return SimulatedDriver.of(self.humans, 0)

    def snapshot(self) -> TrafficSnapshot:
        """The vehicles on the stretch at the current decision, the ego first (what the observation shows)."""
        if self._snapshot is None:
            raise RuntimeError("LaneChangeSumoEnv has no state yet: call reset() first.")
        return self._snapshot

    # ----------------------------------------------------------------- gym API
    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        """Reload SUMO with a seed drawn from the env's generator and place the traffic and the ego.

        :param seed: the seed (fixes SUMO's seed, the placed traffic and the human's draws)
        :param options: ``{"config": {...}}`` updates the config first
        :return: observation and info
        """
        seed = checked_seed(seed)
        overrides = config_option(options)
        super().reset(seed=seed)
        if overrides is not None:
            self._reconfigure(overrides)
        rng, cfg = self.np_random, self.config
        dawdling = self.sumo.dawdling
        sumo_seed = int(rng.integers(SEED_BOUND)) if dawdling > 0 else 0
        options = sumo_options(1.0 / cfg.simulation_frequency, self.sumo.lane_change_model, sumo_seed)
        api = self._simulation.restart(options, reload=dawdling > 0)
        self._destinations, self._routes = {}, set(api.route.getIDList())
        self._apply_network_settings(api)
        ego_lane = self._draw_situation(rng)
        self._schedule_entrance(api, rng)
        api.simulationStep(float(self.sumo.entrance_warmup_s))
        self._place_traffic(api, rng, ego_lane)
        self._start_time = api.simulation.getTime()
        self.time, self.lane_changes = 0.0, 0
        self.episode_components, self.episode_route = np.zeros(len(REWARD_TERMS)), 0.0
        self._snapshot = self._observe()
        self.humans.start_episodes(self._row, self._baseline_probs(self._snapshot)[None], [seed])
        self._episode_over, self._last_actions = False, None
        if self.render_mode == "human":
            self.render()
        return self._observation.copy(), info_values(self.humans.reset_columns(0))

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict]:
        """Let the human respond to the recommendation, have SUMO execute its action and simulate one decision.

        :param action: the recommendation, 0 = left, 1 = keep, 2 = right
        :return: observation, reward, terminated, truncated, info (LaneChange-v0's keys)
        :raises RuntimeError: before the first reset or after the episode ended
        """
        if self._episode_over:
            raise RuntimeError(
                "LaneChangeSumoEnv.step() called "
                + ("before reset()" if self._snapshot is None else "after the episode ended (terminated or truncated)")
                + ": call reset() to start an episode."
            )
        if self._simulation.resume():  # another env of this process used libsumo since
            self._apply_network_settings(self._simulation.api)
            # TraCI's lane-change mode is not in the state file either.
            self._simulation.api.vehicle.setLaneChangeMode(EGO_ID, EGO_LANE_CHANGE_MODE)
        recommended = check_action(action, N_ACTIONS, "The recommended lane change (0 left, 1 keep, 2 right)")
        api, cfg, decision = self._simulation.api, self.config, self._snapshot
        executed = int(self.humans.respond(self._row, np.array([recommended]), self._observation[None])[0])
        allowed = lane_change_allowed(decision, self.layout)
        requested, masked = mask_action(executed, allowed)
        refused = False
        if requested != KEEP:
            target = decision.ego_lane + (-1 if requested == LEFT else 1)
            refused = cfg.safety_check and not gap_is_safe(
                decision, 0, target, cfg.speed_limit, cfg.safety_min_gap, cfg.safety_max_follower_deceleration
            )
            if not refused:
                # Held for this decision's steps only: a request still pending at the next decision would change
                # lanes without the human's say.
                step = 1.0 / cfg.simulation_frequency
                api.vehicle.changeLane(EGO_ID, town06.sumo_lane(target), cfg.decision_period - step / 2)
        crashed = self._advance(api)
        result = self._observe(crashed)
        lane_shift = result.ego_lane - decision.ego_lane
        applied = LEFT if lane_shift < 0 else RIGHT if lane_shift > 0 else KEEP
        # A change SUMO's gap acceptance did not make within the decision counts as refused, as the safety module's.
        refused = refused or (requested != KEEP and applied == KEEP)
        self.lane_changes += applied != KEEP
        self.time = api.simulation.getTime() - self._start_time
        reached = result.ego_position >= cfg.road_length - STOP_LINE_TOLERANCE
        terms = reward_components(decision, applied, result, self.layout, self.weights, crashed)
        self.episode_components += np.fromiter(terms.values(), float)
        if cfg.missed_route_penalty > 0:  # the detour, as LaneChangeSituations-v0's term "route"
            terms["route"] = -cfg.missed_route_penalty if reached and self._missed_route(result) else 0.0
            self.episode_route += terms["route"]
        reward = float(sum(terms.values()))
        self._terms = terms
        self.humans.transition(self._row, self._baseline_probs(result)[None], [reward])
        self._snapshot = result
        self._last_actions = (recommended, executed, applied)
        terminated = crashed or reached
        truncated = not terminated and self.time >= cfg.time_limit_s - 1e-9
        self._episode_over = terminated or truncated
        info = self._step_info(applied, masked, allowed, refused, crashed, reached, self._episode_over)
        if self.render_mode == "human":
            self.render()
        return self._observation.copy(), reward, terminated, truncated, info

    # ----------------------------------------------------------------- SUMO
    def _reconfigure(self, overrides: Mapping[str, Any]) -> None:
        old, merged = self.config, {**self._overrides, **overrides}
        config, sumo = sumo_config(merged, self._scenario)
        updated_config(old, {"situation_observation": config.situation_observation})  # refuses a new space
        # Only a config that passed replaces the env's (a refused one leaves the env as it was).
        self._overrides, self.config = merged, config
        if sumo.backend != self.sumo.backend or sumo.gui != self.sumo.gui:
            self._simulation.close()
            self._simulation = SumoSimulation(sumo.backend, sumo.gui)
        self.sumo = sumo
        self.layout, self.weights = self.config.layout(), self.config.reward_weights()
        self._baseline = None if sumo.baseline == SUMO_BASELINE else baseline_driver(self.config)
        if not same_human(old, self.config):
            self.humans = lane_change_humans(self.config, 1)

    def _apply_network_settings(self, api: Any) -> None:
        """Apply what a state file does not hold: the signal's program, the dawdling and the lanes' speeds.

        The stretch runs at the speed limit, the entrance at the entrance speed (Town06's lanes are all 50 km/h).
        """
        program = SIGNAL_PROGRAM if self.sumo.traffic_light else "off"
        if api.trafficlight.getProgram(town06.TRAFFIC_LIGHT) != program:  # setting it again restarts its cycle
            api.trafficlight.setProgram(town06.TRAFFIC_LIGHT, program)
        api.vehicletype.setImperfection(self.sumo.lane_change_model, self.sumo.dawdling)
        limit, entrance = self.config.speed_limit, self.config.entrance_speed_kmh * KMH
        for edge in (town06.UPSTREAM_EDGE, *(edge for edge, _, _ in town06.STRAIGHT_EDGES)):
            api.edge.setMaxSpeed(edge, limit)
        for road in town06.STRETCH_ROADS - {edge for edge, _, _ in town06.STRAIGHT_EDGES}:
            for lane in range(town06.N_LANES):
                api.lane.setMaxSpeed(f"{road}_{lane}", limit)
        for lane in (f"{town06.ENTRANCE_EDGE}_0", ":822_4_0", f"-18_{town06.ENTRANCE_LANE_ON_MERGE}"):
            api.lane.setMaxSpeed(lane, entrance)

    def _add(self, api: Any, vehicle: str, first_edge: str, destination: int, speed: float | None = None,
             speed_factor: float | None = None, **departure: str) -> None:  # fmt: skip
        """Add a vehicle; its speed factor from the env's generator unless given, its departure speed below it."""
        route = f"{first_edge}_to_{destination}"
        if route not in self._routes:
            api.route.add(route, town06.route_edges(first_edge, destination))
            self._routes.add(route)
        if speed_factor is None:
            speed_factor = float(np.clip(self.np_random.normal(SPEED_FACTOR_MEAN, SPEED_FACTOR_DEVIATION),
                                         *SPEED_FACTOR_RANGE))  # fmt: skip
        if speed is not None:  # SUMO refuses a departure faster than the vehicle's own limit
            departure["departSpeed"] = f"{min(speed, speed_factor * self.config.speed_limit):.3f}"
        api.vehicle.add(vehicle, route, typeID=self.sumo.lane_change_model, **departure)
        api.vehicle.setSpeedFactor(vehicle, speed_factor)
        self._destinations[vehicle] = destination

    def _draw_situation(self, rng: np.random.Generator) -> int:
        """Draw the episode's situation (only the keys that vary, so LaneChangeSumo-v0 draws nothing); its start lane.

        As LaneChangeSituations-v0 draws it: start lane, destination, a flooded entrance and the stopped vehicle
        (uniform over the blocked zone's parts on Town06's edges, clear of the fixed vehicles).
        """
        cfg = self.config
        lanes = cfg.ego_start_lanes
        ego_lane = lanes[int(rng.integers(len(lanes)))] if len(lanes) > 1 else lanes[0]
        turns = cfg.ego_right_turn_probability > 0 and rng.random() < cfg.ego_right_turn_probability
        self._ego_destination = RIGHT_TURN if turns else STRAIGHT
        flood = cfg.entrance_flood_probability
        self._flooded = bool(flood > 0 and rng.random() < flood)
        self._block = None
        if cfg.blocked_lane_probability > 0 and rng.random() < cfg.blocked_lane_probability:
            for _try in range(RANDOM_PLACEMENT_TRIES):
                x, lane = town06.uniform_stop_position(cfg.blocked_zone, rng), int(rng.integers(cfg.lanes_count))
                if all(abs(x - px) > RANDOM_VEHICLE_SPACING for px, pl, _ in cfg.fixed_vehicles if pl == lane):
                    right = lane in self.layout.destination_lanes(RIGHT_TURN)
                    self._block = (x, lane, RIGHT_TURN if right else STRAIGHT)
                    break
        return ego_lane

    def _schedule_entrance(self, api: Any, rng: np.random.Generator) -> None:
        """The entrance flow of the whole episode, its departure times and destinations from ``rng``."""
        cfg = self.config
        horizon, departure, index = self.sumo.entrance_warmup_s + cfg.time_limit_s, 0.0, 0
        right_turn = cfg.entrance_flood_right_turn_probability if self._flooded else cfg.entrance_right_turn_probability
        while departure < horizon:
            destination = RIGHT_TURN if rng.random() < right_turn else STRAIGHT
            self._add(api, f"entrance_{index}", town06.ENTRANCE_EDGE, destination, depart=f"{departure:.3f}",
                      departSpeed="max")  # fmt: skip
            departure += cfg.entrance_headway_s * float(rng.uniform(*ENTRANCE_HEADWAY_JITTER))
            index += 1

    def _place_traffic(self, api: Any, rng: np.random.Generator, ego_lane: int) -> None:
        """The ego, the fixed, the random and the stopped vehicles, placed as LaneChange-v0 places them, inserted."""
        cfg = self.config
        placed = list(cfg.fixed_vehicles)
        block = [self._block] if self._block else []
        for _ in range(cfg.random_vehicles_count):
            for _try in range(RANDOM_PLACEMENT_TRIES):
                x = float(rng.uniform(RANDOM_START_MIN, cfg.road_length - RANDOM_START_MARGIN))
                lane = int(rng.integers(cfg.lanes_count))
                others = [*placed, (0.0, ego_lane, STRAIGHT), *block]  # the ego and the stopped vehicle
                if all(abs(x - px) > RANDOM_VEHICLE_SPACING for px, pl, _ in others if pl == lane):
                    right = rng.random() < cfg.freeway_right_turn_probability
                    placed.append((x, lane, RIGHT_TURN if right else STRAIGHT))
                    break
        now = "now"
        edge, position = town06.departure_place(0.0)
        # The human's desired speed is the limit (the reward's v_des).
        self._add(api, EGO_ID, edge, self._ego_destination, EGO_START_SPEED_FACTOR * cfg.speed_limit, 1.0,
                  depart=now, departLane=str(town06.sumo_lane(ego_lane)), departPos=f"{position:.2f}")  # fmt: skip
        api.vehicle.setLaneChangeMode(EGO_ID, EGO_LANE_CHANGE_MODE)
        speed = TRAFFIC_START_SPEED_FACTOR * cfg.speed_limit
        for index, (x, lane, destination) in enumerate(placed):
            edge, position = town06.departure_place(x)
            destination = town06.reachable_destination(edge, lane, destination)
            self._add(api, f"placed_{index}", edge, destination, speed, depart=now,
                      departLane=str(town06.sumo_lane(lane)), departPos=f"{position:.2f}")  # fmt: skip
        if self._block:
            x, lane, destination = self._block
            edge, position = town06.departure_place(x)  # on an edge (town06.stop_intervals)
            destination = town06.reachable_destination(edge, lane, destination)
            self._add(api, BLOCKED_ID, edge, destination, 0.0, depart=now, departLane=str(town06.sumo_lane(lane)),
                      departPos=f"{position:.2f}")  # fmt: skip
            # A stop (unlike a TraCI speed command) is part of SUMO's saved state, so it survives another env's turn.
            api.vehicle.setStop(BLOCKED_ID, edge, pos=round(position, 2), laneIndex=town06.sumo_lane(lane),
                                duration=BLOCKED_STOP_S)  # fmt: skip
        api.simulationStep()
        inserted = api.vehicle.getIDList()
        if EGO_ID not in inserted:
            raise RuntimeError("SUMO could not insert the ego at its start (the lane was occupied): report the seed.")
        if self._block and BLOCKED_ID not in inserted:  # its place was taken: the episode has no stopped vehicle
            api.vehicle.remove(BLOCKED_ID)
            self._block = None

    def _advance(self, api: Any) -> bool:
        """Simulate one decision period; return whether the ego collided."""
        crashed = False
        for _ in range(self.config.frames_per_decision):
            api.simulationStep()
            crashed = crashed or EGO_ID in api.simulation.getCollidingVehiclesIDList()
        return crashed

    def _observe(self, crashed: bool = False) -> TrafficSnapshot:
        """The snapshot of the vehicles on the stretch (the ego first) and the observation there."""
        vehicles = self._simulation.api.vehicle
        rows: list[tuple[float, float, int, int]] = []
        ego_offset = 0.0
        for vehicle in vehicles.getIDList():
            road = vehicles.getRoadID(vehicle)
            x = vehicles.getPosition(vehicle)[0]
            position = town06.stretch_position(road, vehicles.getLanePosition(vehicle), x)
            if position is None and vehicle != EGO_ID:
                continue
            lane, speed = vehicles.getLaneIndex(vehicle), vehicles.getSpeed(vehicle)
            if vehicle == EGO_ID:
                if position is None:  # past the stop line: it crossed it in the lane it had
                    position, ego_lane = self.config.road_length, self._snapshot.ego_lane
                else:
                    ego_lane = town06.stretch_lane(road, lane)
                    # SUMO's lateral offset grows to the left
                    ego_offset = -vehicles.getLateralLanePosition(vehicle) / self.config.lane_width
                ego = (position, speed, ego_lane, self._ego_destination)
            else:
                rows.append((position, speed, town06.stretch_lane(road, lane), self._destinations.get(vehicle, 0)))
        positions, speeds, lanes, destinations = (np.array(column) for column in zip(ego, *rows, strict=True))
        block = self._block
        snapshot = TrafficSnapshot(
            positions=positions.astype(np.float64),
            speeds=speeds.astype(np.float64),
            lanes=lanes.astype(np.int64),
            destinations=destinations.astype(np.int64),
            ego_lateral_offset=ego_offset,
            ego_changing_lane=abs(ego_offset) > LANE_CHANGE_DONE_OFFSET,
            blocked_lane=None if block is None else block[1],
            blocked_position=np.inf if block is None else block[0],
            entrance_flooded=self._flooded,
        )
        self._observation = observation(snapshot, self.layout, self.config.virtual_distance)
        if self.config.situation_observation:
            situation = situation_observation(snapshot, self.layout, self.config.virtual_distance)
            self._observation = np.concatenate([self._observation, situation])
        self._crashed = crashed
        return snapshot

    def _missed_route(self, snapshot: TrafficSnapshot) -> bool:
        """Whether the ego is in a lane that does not lead to its destination."""
        return snapshot.ego_lane not in self.layout.destination_lanes(snapshot.ego_destination)

    def _baseline_probs(self, snapshot: TrafficSnapshot) -> np.ndarray:
        """The human's own distribution at ``snapshot``: SUMO's wish as a one-hot, or the configured baseline's."""
        if self._baseline is not None:
            where = "the baseline of LaneChangeSumoEnv (config key 'baseline')"
            probs = check_baseline_probs(self._baseline(snapshot, self.layout), N_ACTIONS, where=where)
            return probs / probs.sum()
        probs = np.zeros(N_ACTIONS)
        allowed = lane_change_allowed(snapshot, self.layout)
        api, action = self._simulation.api, KEEP
        if snapshot.ego_position < self.config.road_length:
            for direction, flag, candidate, ok in ((1, LCA_LEFT, LEFT, allowed[0]), (-1, LCA_RIGHT, RIGHT, allowed[1])):
                state = api.vehicle.getLaneChangeState(EGO_ID, direction)[0]
                if ok and state & flag and not state & LCA_BLOCKED:
                    action = candidate
                    break
        probs[action] = 1.0
        return probs

    # ----------------------------------------------------------------- infos and rendering
    def _step_info(self, applied: int, masked: bool, allowed: tuple[bool, bool], refused: bool, crashed: bool,
                   reached: bool, ended: bool) -> dict[str, Any]:  # fmt: skip
        snapshot = self._snapshot
        columns: dict[str, Any] = {
            "applied_action": applied,
            "action_masked": masked,
            "allowed_actions": np.array([allowed[0], True, allowed[1]]),
            "safety_refused": refused,
            "reward_components": self._terms,
            "speed_kmh": snapshot.ego_speed * MS_TO_KMH,
            "lane": snapshot.ego_lane,
            "position": snapshot.ego_position,
            "time": self.time,
            "crashed": crashed,
            **self.humans.step_columns(0),
        }
        if ended:
            components = dict(zip(REWARD_TERMS, self.episode_components, strict=True))
            if self.config.missed_route_penalty > 0:
                components["route"] = self.episode_route
            columns.update(
                travel_time=self.time if reached else np.nan,
                average_speed_kmh=MS_TO_KMH * snapshot.ego_position / self.time,
                lane_changes=self.lane_changes,
                reached_stop_line=reached,
                missed_route=self._missed_route(snapshot),
                episode_reward_components=components,
            )
        return info_values(columns)

    def render(self) -> np.ndarray | None:
        """Draw the current frame with LaneChange-v0's renderer (from SUMO's positions).

        :return: an RGB frame in "rgb_array" mode
        """
        if self.render_mode is None:
            gym.logger.warn('Call LaneChangeSumoEnv(render_mode="rgb_array") or "human" to render.')
            return None
        from sb3_adherence.envs.lane_change.renderer import LaneChangeRenderer, snapshot_frame

        if self._renderer is None:
            self._renderer = LaneChangeRenderer(self.config, self.render_mode)
        theta = float(self.humans.compliance_probabilities[0]) if self._last_actions else None
        actions = self._last_actions or (None, None, None)
        return self._renderer.render(snapshot_frame(self._snapshot, self.layout.lane_width, self.time, self._crashed,
                                                    actions, theta))  # fmt: skip

    def close(self) -> None:
        """End the SUMO simulation and close the renderer's window, if any."""
        self._simulation.close()
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
