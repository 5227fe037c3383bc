"""The traffic of LaneChange-v0: spawning, lane-change decisions and motion of all vehicles, the ego included.

:class:`TrafficModel` keeps the vehicles as arrays (slot 0 is the ego) and steps them with the numba kernels of
:mod:`~sb3_adherence.envs.lane_change.kinematics` (highway-env's IDM, lateral controller and bicycle model).
Traffic behaviour: IDM at a cruise speed; mandatory lane changes toward the destination lanes with a relaxed
gap acceptance, discretionary ones within them for an acceleration gain; drivers still looking for their lanes
slow down and stop before the solid-line zone; after a while stopped there they give up their route. Only
collisions of the ego count (traffic contacts would leave wrecks blocking a lane for the whole episode).
"""

from __future__ import annotations

import numpy as np

from sb3_adherence.envs.lane_change.config import KMH, LaneChangeConfig
from sb3_adherence.envs.lane_change.kinematics import (
    ENTRANCE_LANE,
    VEHICLE_LENGTH,
    decide_lane_changes,
    simulate,
    vehicle_lanes,
)
from sb3_adherence.envs.lane_change.logic import (
    LANE_CHANGE_DONE_OFFSET,
    RIGHT_TURN,
    STRAIGHT,
    TrafficSnapshot,
)

EGO = 0  # the ego's slot
EGO_START_SPEED_FACTOR = 0.8  # ego's speed at reset, times the limit
TRAFFIC_START_SPEED_FACTOR = 0.7  # traffic's speed at reset, times its cruise speed
CRUISE_SPEED_RANGE = (0.9, 1.0)  # traffic cruise speeds, times the limit, uniform
RANDOM_START_MIN = -60.0  # [m] random vehicles start in [RANDOM_START_MIN, road_length - RANDOM_START_MARGIN)
RANDOM_START_MARGIN = 20.0  # [m]
RANDOM_VEHICLE_SPACING = 15.0  # [m] smallest distance of a random vehicle to the others in its lane
RANDOM_PLACEMENT_TRIES = 10  # a random vehicle that finds no room in this many draws is left out
ENTRANCE_HEADWAY_JITTER = (0.5, 1.5)  # entrance headways are entrance_headway_s times this uniform factor
ENTRANCE_CLEARANCE = 2 * VEHICLE_LENGTH + 5.0  # [m] free length needed at the entrance's start to inject a vehicle
EXIT_DISTANCE = 40.0  # [m] past the stop line traffic is removed (it has turned or crossed the intersection)


class TrafficModel:
    """All vehicles of one LaneChange-v0 scene as arrays; slot 0 is the ego.

    :param config: the env's config
    :param rng: the random generator of the traffic (positions, destinations, cruise speeds, entrance times)
    """

    def __init__(self, config: LaneChangeConfig, rng: np.random.Generator) -> None:
        self.config = config
        self.layout = config.layout()
        self.rng = rng
        capacity = config.max_vehicles + 1
        self.active = np.zeros(capacity, dtype=bool)
        self.x = np.zeros(capacity)
        self.y = np.zeros(capacity)
        self.speed = np.zeros(capacity)
        self.heading = np.zeros(capacity)
        self.target_lane = np.zeros(capacity, dtype=np.int64)
        self.destination = np.zeros(capacity, dtype=np.int64)
        self.cruise_speed = np.zeros(capacity)
        self.crashed = np.zeros(capacity, dtype=bool)
        self.waiting_time = np.zeros(capacity)
        self.next_entrance_time = 0.0

    # ----------------------------------------------------------------- spawning and removal
    def populate(self) -> None:
        """Place the ego, the fixed, random and entrance vehicles of a new episode."""
        cfg, limit = self.config, self.config.speed_limit
        self.active[:] = False
        self.spawn(0.0, 0, STRAIGHT, EGO_START_SPEED_FACTOR * limit, limit)
        placed = list(cfg.fixed_vehicles)
        for _ in range(cfg.random_vehicles_count):
            for _try in range(RANDOM_PLACEMENT_TRIES):
                x = float(self.rng.uniform(RANDOM_START_MIN, cfg.road_length - RANDOM_START_MARGIN))
                lane = int(self.rng.integers(cfg.lanes_count))
                others = placed + [(0.0, 0, STRAIGHT)]  # the ego
                if all(abs(x - px) > RANDOM_VEHICLE_SPACING for px, pl, _ in others if pl == lane):
                    destination = RIGHT_TURN if self.rng.random() < cfg.freeway_right_turn_probability else STRAIGHT
                    placed.append((x, lane, destination))
                    break
        for x, lane, destination in placed:
            cruise = limit * float(self.rng.uniform(*CRUISE_SPEED_RANGE))
            self.spawn(x, lane, destination, TRAFFIC_START_SPEED_FACTOR * cruise, cruise)
        for x in cfg.initial_entrance_positions:
            self.spawn_entrance(float(x))
        self.next_entrance_time = float(cfg.entrance_headway_s * self.rng.uniform(*ENTRANCE_HEADWAY_JITTER))

    def spawn(self, x: float, lane: int, destination: int, speed: float, cruise: float) -> bool:
        """Add a vehicle in the first free slot, on its lane's centre, heading along the road.

        :param x: longitudinal position [m]
        :param lane: lane (-1 the entrance)
        :param destination: STRAIGHT or RIGHT_TURN
        :param speed: initial speed [m/s]
        :param cruise: cruise speed [m/s]
        :return: whether there was a free slot
        """
        free = np.flatnonzero(~self.active)
        if free.size == 0:
            return False
        slot = int(free[0])
        self.active[slot] = True
        self.x[slot], self.y[slot], self.speed[slot], self.heading[slot] = x, lane * self.layout.lane_width, speed, 0.0
        self.target_lane[slot], self.destination[slot] = lane, destination
        self.cruise_speed[slot], self.crashed[slot], self.waiting_time[slot] = cruise, False, 0.0
        return True

    def spawn_entrance(self, x: float) -> bool:
        """Add an entrance vehicle at ``x`` with a random destination and cruise speed."""
        cfg = self.config
        destination = RIGHT_TURN if self.rng.random() < cfg.entrance_right_turn_probability else STRAIGHT
        cruise = cfg.speed_limit * float(self.rng.uniform(*CRUISE_SPEED_RANGE))
        return self.spawn(x, ENTRANCE_LANE, destination, cfg.entrance_speed_kmh * KMH, cruise)

    # ----------------------------------------------------------------- decisions and motion
    def lanes(self) -> np.ndarray:
        """Lane of every slot, by lateral position."""
        return vehicle_lanes(self.y, self.layout.lane_width, self.layout.n_lanes)

    def decide(self, time: float) -> None:
        """Once per decision: remove exited traffic, inject entrance traffic, decide traffic lane changes.

        :param time: the time since reset [s]
        """
        cfg = self.config
        exited = self.active & (self.x > cfg.road_length + EXIT_DISTANCE)
        exited[EGO] = False
        self.active &= ~exited
        if time >= self.next_entrance_time:
            start = -cfg.entrance_upstream_length
            blocked = self.active & (self.lanes() == ENTRANCE_LANE) & (self.x < start + ENTRANCE_CLEARANCE)
            if not blocked.any() and self.spawn_entrance(start):
                jitter = float(self.rng.uniform(*ENTRANCE_HEADWAY_JITTER))
                self.next_entrance_time = time + cfg.entrance_headway_s * jitter
        slots = np.flatnonzero(self.active)
        target, destination, waiting = self.target_lane[slots], self.destination[slots], self.waiting_time[slots]
        road = (
            self.layout.solid_zone_start,
            cfg.merge_zone_start,
            cfg.merge_zone_end,
            self.layout.n_lanes - self.layout.right_turn_lanes,
            self.layout.n_lanes,
            cfg.decision_period,
            cfg.traffic_give_up_time_s,
        )
        limits = (cfg.traffic_min_gap, cfg.safety_min_gap, cfg.traffic_lane_change_gain)
        x, speed, lanes = self.x[slots], self.speed[slots], self.lanes()[slots]
        decide_lane_changes(
            x, speed, lanes, target, destination, self.cruise_speed[slots], self.crashed[slots], waiting, road, limits
        )
        self.target_lane[slots], self.destination[slots], self.waiting_time[slots] = target, destination, waiting

    def step(self, frames: int) -> None:
        """Move all vehicles over ``frames`` simulation frames (IDM, lateral control, bicycle model, ego crashes).

        :param frames: number of frames of 1 / simulation_frequency s
        """
        cfg, layout = self.config, self.layout
        slots = np.flatnonzero(self.active)
        arrays = [array[slots] for array in (self.x, self.y, self.speed, self.heading, self.crashed)]
        road = (
            layout.lane_width,
            float(layout.n_lanes),
            layout.n_lanes - layout.right_turn_lanes,
            layout.solid_zone_start,
            cfg.merge_zone_end,
            cfg.road_length - cfg.turn_slowdown_distance,
            cfg.turn_speed_kmh * KMH,
            cfg.entrance_speed_kmh * KMH,
            cfg.gap_search_speed_factor,
        )
        x, y, speed, heading, crashed = arrays
        simulate(
            x,
            y,
            speed,
            heading,
            self.target_lane[slots],
            self.destination[slots],
            self.cruise_speed[slots],
            crashed,
            frames,
            1.0 / cfg.simulation_frequency,
            road,
        )
        self.x[slots], self.y[slots], self.speed[slots], self.heading[slots], self.crashed[slots] = arrays

    # ----------------------------------------------------------------- state
    @property
    def ego_crashed(self) -> bool:
        """Whether the ego has crashed."""
        return bool(self.crashed[EGO])

    def steer_ego(self, lane: int) -> None:
        """Start the ego's change to ``lane``."""
        self.target_lane[EGO] = lane

    def snapshot(self) -> TrafficSnapshot:
        """The plain state of the active vehicles, the ego first.

        :return: the snapshot the decision logic works on
        """
        slots = np.flatnonzero(self.active)
        lanes = self.lanes()[slots]
        offset = (self.y[EGO] - lanes[EGO] * self.layout.lane_width) / self.layout.lane_width
        changing = bool(self.target_lane[EGO] != lanes[EGO] or abs(offset) > LANE_CHANGE_DONE_OFFSET)
        return TrafficSnapshot(
            positions=self.x[slots],
            speeds=self.speed[slots],
            lanes=lanes,
            destinations=self.destination[slots],
            ego_lateral_offset=float(offset),
            ego_changing_lane=changing,
            target_lanes=self.target_lane[slots],
        )
