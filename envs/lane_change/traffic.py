"""The traffic of LaneChange-v0: spawning, lane-change decisions and motion of all vehicles, the ego included.

:class:`TrafficBatch` keeps the vehicles of N scenes as padded arrays (one row per scene, slot 0 the ego) and steps
them with the numba kernels of :mod:`~sb3_adherence.envs.lane_change.kinematics` (highway-env's IDM, lateral
controller and bicycle model), all scenes in one kernel call; :class:`TrafficModel` is one scene of it.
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
    INACTIVE_LANE,
    VEHICLE_LENGTH,
    ego_lane_state,
    move_rows,
    prepare_entrances,
    scene_lanes,
)
from sb3_adherence.envs.lane_change.logic import (
    RIGHT_TURN,
    STRAIGHT,
    TrafficSnapshot,
)

EGO = 0  # the ego's slot
NO_BLOCK = INACTIVE_LANE  # blocked_lane of a scene with no stopped vehicle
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


class TrafficBatch:
    """The vehicles of ``n_scenes`` LaneChange-v0 scenes as arrays of shape (n_scenes, slots); slot 0 is the ego.

    Empty slots have ``active`` False and count in no lane. Scene ``e`` draws from ``rngs[e]`` only (set by
    :meth:`populate`), so it evolves as it would alone.

    :param config: the env's config
    :param n_scenes: number of scenes
    """

    STATE = ("active", "x", "y", "speed", "heading", "target_lane", "destination", "cruise_speed", "crashed",
             "waiting_time")  # fmt: skip

    def __init__(self, config: LaneChangeConfig, n_scenes: int) -> None:
        self.config = config
        self.layout = config.layout()
        self.n_scenes = n_scenes
        shape = (n_scenes, config.max_vehicles + 1)
        self.active = np.zeros(shape, dtype=bool)
        self.crashed = np.zeros(shape, dtype=bool)
        self.x, self.y, self.speed, self.heading, self.cruise_speed, self.waiting_time = np.zeros((6, *shape))
        self.target_lane = np.full(shape, INACTIVE_LANE, dtype=np.int64)
        self.destination = np.zeros(shape, dtype=np.int64)
        self.next_entrance_time = np.zeros(n_scenes)
        # The episode's situation (config keys ego_start_lanes ... entrance_flood_*), drawn by populate.
        self.ego_destination = np.full(n_scenes, STRAIGHT, dtype=np.int64)
        self.blocked_lane = np.full(n_scenes, NO_BLOCK, dtype=np.int64)
        self.blocked_x = np.full(n_scenes, np.inf)
        self.entrance_flooded = np.zeros(n_scenes, dtype=bool)
        self.rngs: list[np.random.Generator | None] = [None] * n_scenes
        self._all = np.ones(n_scenes, dtype=bool)
        lane_width, n_lanes, first_right = self.layout.lane_width, self.layout.n_lanes, self._first_right
        cfg = config
        self._decide_road = (
            self.layout.solid_zone_start, cfg.merge_zone_start, cfg.merge_zone_end, first_right, n_lanes,
            cfg.decision_period, cfg.traffic_give_up_time_s,
        )  # fmt: skip
        self._limits = (cfg.traffic_min_gap, cfg.safety_min_gap, cfg.traffic_lane_change_gain)
        self._motion_road = (
            lane_width, float(n_lanes), first_right, self.layout.solid_zone_start, cfg.merge_zone_end,
            cfg.road_length - cfg.turn_slowdown_distance, cfg.turn_speed_kmh * KMH, cfg.entrance_speed_kmh * KMH,
            cfg.gap_search_speed_factor,
        )  # fmt: skip

    @property
    def _first_right(self) -> int:
        return self.layout.n_lanes - self.layout.right_turn_lanes

    # ----------------------------------------------------------------- spawning and removal
    def populate(self, scene: int, rng: np.random.Generator) -> None:
        """Place the ego, the fixed, random and entrance vehicles of a new episode of ``scene``.

        :param scene: the row
        :param rng: the scene's random generator from now on
        """
        cfg, limit = self.config, self.config.speed_limit
        self.rngs[scene] = rng
        ego_lane, block = self._draw_situation(scene, rng)
        vehicles = [(0.0, ego_lane, self.ego_destination[scene], EGO_START_SPEED_FACTOR * limit, limit)]  # the ego
        placed = list(cfg.fixed_vehicles)
        for _ in range(cfg.random_vehicles_count):
            for _try in range(RANDOM_PLACEMENT_TRIES):
                x = float(rng.uniform(RANDOM_START_MIN, cfg.road_length - RANDOM_START_MARGIN))
                lane = int(rng.integers(cfg.lanes_count))
                others = placed + [(0.0, ego_lane, STRAIGHT)] + block  # the ego and the stopped vehicle
                if all(abs(x - px) > RANDOM_VEHICLE_SPACING for px, pl, _ in others if pl == lane):
                    destination = RIGHT_TURN if rng.random() < cfg.freeway_right_turn_probability else STRAIGHT
                    placed.append((x, lane, destination))
                    break
        slow = range(len(cfg.fixed_vehicles), len(cfg.fixed_vehicles) + cfg.slow_vehicles_count)
        for index, (x, lane, destination) in enumerate(placed):
            cruise = limit * float(rng.uniform(*CRUISE_SPEED_RANGE))  # drawn for the slow ones too: the same stream
            cruise = cfg.slow_vehicle_speed_kmh * KMH if index in slow else cruise
            vehicles.append((x, lane, destination, TRAFFIC_START_SPEED_FACTOR * cruise, cruise))
        vehicles += [self._entrance_vehicle(scene, float(x)) for x in cfg.initial_entrance_positions]
        vehicles += [(x, lane, destination, 0.0, 0.0) for x, lane, destination in block]
        self.next_entrance_time[scene] = float(cfg.entrance_headway_s * rng.uniform(*ENTRANCE_HEADWAY_JITTER))
        # The config leaves room for all of them (max_vehicles): they fill the first slots, in order.
        x, lane, destination, speed, cruise = (np.array(column) for column in zip(*vehicles, strict=True))
        count = len(vehicles)
        self.active[scene], self.target_lane[scene] = False, INACTIVE_LANE
        self.active[scene, :count], self.x[scene, :count] = True, x
        self.y[scene, :count] = lane * self.layout.lane_width
        self.speed[scene, :count], self.heading[scene, :count], self.target_lane[scene, :count] = speed, 0.0, lane
        self.destination[scene, :count], self.cruise_speed[scene, :count] = destination, cruise
        self.crashed[scene, :count], self.waiting_time[scene, :count] = False, 0.0
        # The stopped vehicle, last, counts as crashed: it neither moves nor changes lanes (a breakdown).
        self.crashed[scene, count - len(block) : count] = True

    def _draw_situation(self, scene: int, rng: np.random.Generator) -> tuple[int, list[tuple[float, int, int]]]:
        """Draw the episode's situation of ``scene`` (only the keys that vary, so the paper's scenario draws nothing).

        :return: the ego's start lane, and the stopped vehicle as a [(position, lane, destination)] (or [])
        """
        cfg, layout = self.config, self.layout
        lanes = cfg.ego_start_lanes
        ego_lane = lanes[int(rng.integers(len(lanes)))] if len(lanes) > 1 else lanes[0]
        turns = cfg.ego_right_turn_probability > 0 and rng.random() < cfg.ego_right_turn_probability
        self.ego_destination[scene] = RIGHT_TURN if turns else STRAIGHT
        flood = cfg.entrance_flood_probability
        self.entrance_flooded[scene] = flood > 0 and rng.random() < flood
        block: list[tuple[float, int, int]] = []
        if cfg.blocked_lane_probability > 0 and rng.random() < cfg.blocked_lane_probability:
            for _try in range(RANDOM_PLACEMENT_TRIES):
                x, lane = float(rng.uniform(*cfg.blocked_zone)), int(rng.integers(cfg.lanes_count))
                if all(abs(x - px) > RANDOM_VEHICLE_SPACING for px, pl, _ in cfg.fixed_vehicles if pl == lane):
                    block = [(x, lane, RIGHT_TURN if lane in layout.destination_lanes(RIGHT_TURN) else STRAIGHT)]
                    break
        self.blocked_lane[scene], self.blocked_x[scene] = (block[0][1], block[0][0]) if block else (NO_BLOCK, np.inf)
        return ego_lane, block

    def spawn(self, scene: int, x: float, lane: int, destination: int, speed: float, cruise: float) -> bool:
        """Add a vehicle to ``scene`` in its first free slot, on its lane's centre, heading along the road.

        :param scene: the row
        :param x: longitudinal position [m]
        :param lane: lane (-1 the entrance)
        :param destination: STRAIGHT or RIGHT_TURN
        :param speed: initial speed [m/s]
        :param cruise: cruise speed [m/s]
        :return: whether there was a free slot
        """
        slot = scene, int(np.argmin(self.active[scene]))  # the first free one
        if self.active[slot]:
            return False
        self.active[slot] = True
        self.x[slot], self.y[slot], self.speed[slot], self.heading[slot] = x, lane * self.layout.lane_width, speed, 0.0
        self.target_lane[slot], self.destination[slot] = lane, destination
        self.cruise_speed[slot], self.crashed[slot], self.waiting_time[slot] = cruise, False, 0.0
        return True

    def spawn_entrance(self, scene: int, x: float) -> bool:
        """Add an entrance vehicle to ``scene`` at ``x`` with a random destination and cruise speed."""
        return self.spawn(scene, *self._entrance_vehicle(scene, x))

    def _entrance_vehicle(self, scene: int, x: float) -> tuple[float, int, int, float, float]:
        """(x, lane, destination, speed, cruise speed) of a new entrance vehicle, its destination and cruise drawn."""
        cfg, rng = self.config, self.rngs[scene]
        flooded = self.entrance_flooded[scene]
        right_turn = cfg.entrance_flood_right_turn_probability if flooded else cfg.entrance_right_turn_probability
        destination = RIGHT_TURN if rng.random() < right_turn else STRAIGHT
        cruise = cfg.speed_limit * float(rng.uniform(*CRUISE_SPEED_RANGE))
        return x, ENTRANCE_LANE, destination, cfg.entrance_speed_kmh * KMH, cruise

    # ----------------------------------------------------------------- decisions and motion
    def lanes(self) -> np.ndarray:
        """Lane of every slot, by lateral position (``INACTIVE_LANE`` for empty slots)."""
        lanes = np.empty(self.active.shape, dtype=np.int64)
        for scene in range(self.n_scenes):
            lanes[scene] = scene_lanes(self.y[scene], self.active[scene], self.layout.lane_width, self.layout.n_lanes)
        return lanes

    def decide(self, times: np.ndarray, rows: np.ndarray | None = None) -> None:
        """Once per decision: remove exited traffic, inject entrance traffic, decide traffic lane changes.

        :param times: the time since reset of every scene [s]
        :param rows: the scenes to update (all by default)
        """
        cfg, rows = self.config, self._all if rows is None else rows
        start = -cfg.entrance_upstream_length
        due = prepare_entrances(
            self.x, self.y, self.active, rows, times, self.next_entrance_time, cfg.road_length + EXIT_DISTANCE,
            start + ENTRANCE_CLEARANCE, self.layout.lane_width, self.layout.n_lanes,
        )  # fmt: skip
        for scene in np.flatnonzero(due).tolist():
            if self.spawn_entrance(scene, start):
                jitter = float(self.rngs[scene].uniform(*ENTRANCE_HEADWAY_JITTER))
                self.next_entrance_time[scene] = times[scene] + cfg.entrance_headway_s * jitter
        self._move(rows, True, 0)

    def step(self, frames: int, rows: np.ndarray | None = None) -> None:
        """Move all vehicles over ``frames`` simulation frames (IDM, lateral control, bicycle model, ego crashes).

        :param frames: number of frames of 1 / simulation_frequency s
        :param rows: the scenes to move (all by default)
        """
        self._move(self._all if rows is None else rows, False, frames)

    def _move(self, rows: np.ndarray, decide: bool, frames: int) -> None:
        move_rows(
            self.x, self.y, self.speed, self.heading, self.target_lane, self.destination, self.cruise_speed,
            self.crashed, self.waiting_time, self.active, rows, decide, frames, 1.0 / self.config.simulation_frequency,
            self._decide_road, self._limits, self._motion_road,
        )  # fmt: skip

    # ----------------------------------------------------------------- state
    def snapshot(self, scene: int) -> TrafficSnapshot:
        """The plain state of the active vehicles of ``scene``, the ego first.

        :param scene: the row
        :return: the snapshot the decision logic works on
        """
        slots = np.flatnonzero(self.active[scene])
        lane_width = self.layout.lane_width
        lanes = scene_lanes(self.y[scene], self.active[scene], lane_width, self.layout.n_lanes)[slots]
        offset, changing = ego_lane_state(self.y[scene], self.target_lane[scene], lanes, lane_width)
        return TrafficSnapshot(
            positions=self.x[scene, slots],
            speeds=self.speed[scene, slots],
            lanes=lanes,
            destinations=self.destination[scene, slots],
            ego_lateral_offset=float(offset),
            ego_changing_lane=bool(changing),
            target_lanes=self.target_lane[scene, slots],
            blocked_lane=None if self.blocked_lane[scene] == NO_BLOCK else int(self.blocked_lane[scene]),
            blocked_position=float(self.blocked_x[scene]),
            entrance_flooded=bool(self.entrance_flooded[scene]),
        )


class TrafficModel:
    """The vehicles of one LaneChange-v0 scene (spawn, decide, step, snapshot): one row of a :class:`TrafficBatch`.

    The arrays (``x``, ``speed``, ``active``, ...; slot 0 is the ego) are views of the batch's row.

    :param config: the env's config
    :param rng: the random generator of the traffic (positions, destinations, cruise speeds, entrance times)
    :param batch: the batch holding the scene (a new one-scene batch by default)
    :param scene: the scene's row in ``batch``
    """

    def __init__(
        self,
        config: LaneChangeConfig,
        rng: np.random.Generator,
        batch: TrafficBatch | None = None,
        scene: int = 0,
    ) -> None:
        self.batch = batch or TrafficBatch(config, 1)
        self.config, self.layout, self.scene = config, self.batch.layout, scene
        self.rng = self.batch.rngs[scene] = rng
        for name in TrafficBatch.STATE:
            setattr(self, name, getattr(self.batch, name)[scene])
        self._row = np.arange(self.batch.n_scenes) == scene

    @property
    def next_entrance_time(self) -> float:
        """When the next entrance vehicle is due [s since reset]."""
        return float(self.batch.next_entrance_time[self.scene])

    @next_entrance_time.setter
    def next_entrance_time(self, value: float) -> None:
        self.batch.next_entrance_time[self.scene] = value

    def populate(self) -> None:
        """Place the ego, the fixed, random and entrance vehicles of a new episode."""
        self.batch.populate(self.scene, self.rng)

    def spawn(self, x: float, lane: int, destination: int, speed: float, cruise: float) -> bool:
        """Add a vehicle (see :meth:`TrafficBatch.spawn`)."""
        return self.batch.spawn(self.scene, x, lane, destination, speed, cruise)

    def lanes(self) -> np.ndarray:
        """Lane of every slot, by lateral position (``INACTIVE_LANE`` for empty slots)."""
        return scene_lanes(self.y, self.active, self.layout.lane_width, self.layout.n_lanes)

    def decide(self, time: float) -> None:
        """Once per decision: remove exited traffic, inject entrance traffic, decide traffic lane changes.

        :param time: the time since reset [s]
        """
        self.batch.decide(np.full(self.batch.n_scenes, time), self._row)

    def step(self, frames: int) -> None:
        """Move the vehicles over ``frames`` simulation frames."""
        self.batch.step(frames, self._row)

    @property
    def ego_crashed(self) -> bool:
        """Whether the ego has crashed."""
        return bool(self.crashed[EGO])

    def steer_ego(self, lane: int) -> None:
        """Start the ego's change to ``lane``."""
        self.target_lane[EGO] = lane

    def snapshot(self) -> TrafficSnapshot:
        """The plain state of the active vehicles, the ego first (see :meth:`TrafficBatch.snapshot`)."""
        return self.batch.snapshot(self.scene)
