"""Decision logic of the lane-change environment, on plain arrays (no simulator objects).

Everything here is computed from a :class:`TrafficSnapshot` (plain numpy arrays of the vehicles' states) and a
:class:`RoadLayout`: the key vehicles and the paper's virtual vehicles, the observation, the action masking, the
safety check of a gap, the reward terms and the baseline drivers. The traffic model
(:mod:`sb3_adherence.envs.lane_change.traffic`) builds the snapshots. Each function here wraps the one definition
of its rule, a numba kernel of :mod:`~sb3_adherence.envs.lane_change.kinematics` that the batched env
(:mod:`~sb3_adherence.envs.lane_change.batch`) runs on all its scenes at once.

Lanes are numbered as the freeway's lanes from the left: 0 is the leftmost freeway lane, ``n_lanes - 1`` the
rightmost, and :data:`ENTRANCE_LANE` (-1) the entrance lane merging from the left.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from sb3_adherence.envs.lane_change import kinematics
from sb3_adherence.envs.lane_change.kinematics import (  # noqa: F401 (the numbering of lanes and actions)
    ENTRANCE_LANE,
    KEEP,
    KEY_VEHICLE_NAMES,
    LANE_CHANGE_DONE_OFFSET,
    LEFT,
    MIN_CLOSING_SPEED,
    OBSERVATION_FIELDS,
    RIGHT,
    RIGHT_TURN,
    STRAIGHT,
    VEHICLE_LENGTH,
)

N_ACTIONS = 3


@dataclass(frozen=True)
class RoadLayout:
    """The road geometry the decision logic needs (built by ``LaneChangeConfig.layout()``, which holds the defaults).

    :param n_lanes: number of freeway lanes
    :param lane_width: lane width [m]
    :param road_length: distance from the ego's start (x = 0) to the stop line [m]
    :param solid_zone_length: length of the no-lane-change zone that ends at the stop line [m]
    :param speed_limit: speed limit [m/s]
    :param right_turn_lanes: number of right-turn-only lanes (the rightmost ones)
    :param lane_change_duration: how long a lane change takes [s], for the availability of a change
    """

    n_lanes: int
    lane_width: float
    road_length: float
    solid_zone_length: float
    speed_limit: float
    right_turn_lanes: int
    lane_change_duration: float

    @property
    def solid_zone_start(self) -> float:
        """Longitudinal position where the solid-line zone begins [m]."""
        return self.road_length - self.solid_zone_length

    def destination_lanes(self, destination: int) -> tuple[int, ...]:
        """Lanes from which a destination can be reached at the stop line.

        :param destination: :data:`STRAIGHT` or :data:`RIGHT_TURN`
        :return: the lane numbers
        """
        first_right = self.n_lanes - self.right_turn_lanes
        if destination == RIGHT_TURN:
            return tuple(range(first_right, self.n_lanes))
        return tuple(range(first_right))


@dataclass(frozen=True)
class TrafficSnapshot:
    """Plain state of all vehicles at one instant; index ``ego_index`` is the ego.

    :param positions: longitudinal positions [m] (ego start at 0, stop line at ``RoadLayout.road_length``)
    :param speeds: speeds [m/s]
    :param lanes: lane numbers (by lateral position; -1 is the entrance lane)
    :param destinations: :data:`STRAIGHT` or :data:`RIGHT_TURN` per vehicle
    :param ego_lateral_offset: ego's lateral offset from its lane's centre, in lane widths (positive is right)
    :param ego_changing_lane: whether the ego is in the middle of a lane change
    :param ego_index: index of the ego in the arrays
    :param target_lanes: lanes the vehicles are moving into (None: their current lanes); a vehicle changing
        lanes occupies both for the safety check of a gap
    :param blocked_lane: the lane of the episode's stopped vehicle (None: no lane is blocked)
    :param blocked_position: its longitudinal position [m]
    :param entrance_flooded: whether the episode's on-ramp is flooded (config key ``entrance_flood_probability``)
    """

    positions: np.ndarray
    speeds: np.ndarray
    lanes: np.ndarray
    destinations: np.ndarray
    ego_lateral_offset: float = 0.0
    ego_changing_lane: bool = False
    ego_index: int = 0
    target_lanes: np.ndarray | None = None
    blocked_lane: int | None = None
    blocked_position: float = math.inf
    entrance_flooded: bool = False

    @property
    def ego_destination(self) -> int:
        """The ego's destination, :data:`STRAIGHT` or :data:`RIGHT_TURN`."""
        return int(self.destinations[self.ego_index])

    @property
    def ego_position(self) -> float:
        """Ego's longitudinal position [m]."""
        return float(self.positions[self.ego_index])

    @property
    def ego_speed(self) -> float:
        """Ego's speed [m/s]."""
        return float(self.speeds[self.ego_index])

    @property
    def ego_lane(self) -> int:
        """Ego's lane number."""
        return int(self.lanes[self.ego_index])


def neighbour_in_lane(snapshot: TrafficSnapshot, lane: int, ahead: bool) -> int:
    """Index of the closest vehicle ahead of (or behind) the ego in ``lane``, or -1 when there is none.

    :param snapshot: the traffic state
    :param lane: the lane to search
    :param ahead: search for a leader (True) or a follower (False)
    :return: the vehicle's index, or -1
    """
    return kinematics.closest_in_lane(snapshot.positions, snapshot.lanes, snapshot.ego_index, lane, ahead)


def side_lane_exists(snapshot: TrafficSnapshot, layout: RoadLayout, direction: int) -> bool:
    """Whether a freeway lane exists on one side of the ego (the entrance lane does not count: it is forbidden).

    :param snapshot: the traffic state
    :param layout: the road
    :param direction: -1 for left, +1 for right
    :return: whether the lane exists
    """
    return 0 <= snapshot.ego_lane + direction < layout.n_lanes


def key_vehicles(snapshot: TrafficSnapshot, layout: RoadLayout) -> np.ndarray:
    """Indices of the five key vehicles, in :data:`KEY_VEHICLE_NAMES` order; -1 where missing.

    A side lane that does not exist (the ego in an edge lane) gives -1 for both of its vehicles.

    :param snapshot: the traffic state
    :param layout: the road
    :return: int array of shape (5,)
    """
    return kinematics.key_vehicles(*_arrays(snapshot)[::2], snapshot.ego_index, layout.n_lanes)


def key_vehicle_states(snapshot: TrafficSnapshot, layout: RoadLayout, virtual_distance: float) -> np.ndarray:
    """States [position, speed, lane] of the five key vehicles, virtual vehicles filling the gaps.

    The paper's virtual vehicle stands ``virtual_distance`` ahead (for a leader) or behind (for a follower) of
    the ego, in the lane it is missing from (which may lie off the road), at the ego's speed.

    :param snapshot: the traffic state
    :param layout: the road
    :param virtual_distance: distance of the virtual vehicles from the ego [m]
    :return: float array of shape (5, 3), absolute positions
    """
    positions, speeds, lanes = _arrays(snapshot)
    return kinematics.key_vehicle_states(positions, speeds, lanes, snapshot.ego_index, layout.n_lanes, virtual_distance)


#: Length of the observation vector of :func:`observation` (its entries: ``OBSERVATION_FIELDS``).
OBSERVATION_SIZE = len(OBSERVATION_FIELDS)
#: The observation is clipped to [-OBSERVATION_BOUND, OBSERVATION_BOUND].
OBSERVATION_BOUND = 2.0
#: Appended to the observation with config key ``situation_observation`` (LaneChangeSituations-v0): what the driver
#: knows of the episode's situation (its destination, the stopped vehicle's lane and distance, a flooded on-ramp).
SITUATION_OBSERVATION_FIELDS = ("ego_destination", "blocked_lane", "blocked_distance", "entrance_flooded")


def lane_changes_to_destination(lanes: Any, destinations: Any, n_lanes: int, right_turn_lanes: int) -> Any:
    """The lane changes from ``lanes`` to the nearest lane of ``destinations``, signed: positive to the right.

    Elementwise on numpy arrays or torch tensors of floats (the learners' shaping and features read it from
    observations): a right turn needs the right ``right_turn_lanes`` lanes, straight on the others (as
    :meth:`RoadLayout.destination_lanes`).

    :param lanes: the ego's lanes (0 the leftmost)
    :param destinations: :data:`STRAIGHT` (0) or :data:`RIGHT_TURN` (1) each
    :param n_lanes: the freeway's lanes
    :param right_turn_lanes: its right-turn lanes
    """
    first_right = n_lanes - right_turn_lanes
    to_turn = (first_right - lanes).clip(min=0)  # right, into the right-turn lanes
    to_straight = (lanes - first_right + 1).clip(min=0)  # left, into the straight lanes
    return destinations * to_turn - (1 - destinations) * to_straight


def observation_fields(situation_observation: bool) -> tuple[str, ...]:
    """The observation's entries: :data:`OBSERVATION_FIELDS`, then the situation's if ``situation_observation``.

    :param situation_observation: the config key of that name
    :return: the field names, in order
    """
    return OBSERVATION_FIELDS + (SITUATION_OBSERVATION_FIELDS if situation_observation else ())


def observation(snapshot: TrafficSnapshot, layout: RoadLayout, virtual_distance: float) -> np.ndarray:
    """The paper's state, normalized (see the README for the layout).

    Ego: [position / road_length, speed / speed_limit, lane / (n_lanes - 1)]; each key vehicle:
    [(position - ego position) / virtual_distance, speed / speed_limit, lane / (n_lanes - 1)]; then the ego's
    lateral offset (lane widths) and the distance to the solid-line zone / road_length (0 inside it).
    Values are clipped to [-:data:`OBSERVATION_BOUND`, :data:`OBSERVATION_BOUND`].

    :param snapshot: the traffic state
    :param layout: the road
    :param virtual_distance: distance of the virtual vehicles [m], also the relative-position scale
    :return: float32 array of shape (:data:`OBSERVATION_SIZE`,)
    """
    out = np.empty(OBSERVATION_SIZE, dtype=np.float32)
    road = (float(layout.n_lanes), layout.road_length, layout.solid_zone_start, layout.speed_limit, virtual_distance)
    positions, speeds, lanes = _arrays(snapshot)
    offset = float(snapshot.ego_lateral_offset)
    kinematics.observation(positions, speeds, lanes, snapshot.ego_index, offset, road, OBSERVATION_BOUND, out)
    return out


def situation_observation(snapshot: TrafficSnapshot, layout: RoadLayout, virtual_distance: float) -> np.ndarray:
    """The situation's entries (:data:`SITUATION_OBSERVATION_FIELDS`) of a snapshot, as LaneChangeSituations-v0's.

    The destination (0 straight, 1 the right turn); the stopped vehicle's lane / (n_lanes - 1) and its distance
    ahead / virtual_distance (-1 and the bound where there is none, or once it is behind the ego); whether the
    entrance is flooded (0 or 1). LaneChange-v0's vector env computes the same entries for all scenes at once
    (``batch``); a test ties the two together.

    :param snapshot: the traffic state
    :param layout: the road
    :param virtual_distance: distance of the virtual vehicles [m], also the relative-position scale
    :return: float32 array of 4
    """
    ahead = snapshot.blocked_lane is not None and snapshot.blocked_position > snapshot.ego_position
    distance = (snapshot.blocked_position - snapshot.ego_position) / virtual_distance if ahead else np.inf
    return np.array([
        snapshot.ego_destination == RIGHT_TURN,
        snapshot.blocked_lane / max(layout.n_lanes - 1, 1) if ahead else -1.0,
        min(distance, OBSERVATION_BOUND),
        snapshot.entrance_flooded,
    ], dtype=np.float32)  # fmt: skip


def lane_change_allowed(snapshot: TrafficSnapshot, layout: RoadLayout) -> tuple[bool, bool]:
    """Whether a left and a right change are allowed by the road (before any safety check).

    A change is not allowed toward a missing or forbidden lane (the entrance lane), while a change is in
    progress, within the solid-line zone, or into it: a change that would still be under way when the ego
    reaches the zone (at its current speed, over ``layout.lane_change_duration``) counts as one into the zone.

    :param snapshot: the traffic state
    :param layout: the road
    :return: (left allowed, right allowed)
    """
    left, right = kinematics.lane_change_allowed(
        snapshot.ego_position, snapshot.ego_speed, snapshot.ego_lane, bool(snapshot.ego_changing_lane),
        layout.n_lanes, layout.solid_zone_start, layout.lane_change_duration,
    )  # fmt: skip
    return bool(left), bool(right)


def mask_action(action: int, allowed: tuple[bool, bool]) -> tuple[int, bool]:
    """Replace a lane change the road does not allow by keep.

    :param action: LEFT, KEEP or RIGHT
    :param allowed: (left allowed, right allowed), from :func:`lane_change_allowed`
    :return: (the action to execute, whether it was masked)
    """
    applied, masked = kinematics.mask_action(int(action), bool(allowed[0]), bool(allowed[1]))
    return int(applied), bool(masked)


def gap_is_safe(
    snapshot: TrafficSnapshot,
    subject: int,
    target_lane: int,
    desired_speed: float,
    minimum_gap: float,
    max_follower_deceleration: float,
) -> bool:
    """Whether vehicle ``subject`` can move into ``target_lane`` without a collision or a hard brake behind it.

    Safe when the bumper gaps to the new leader and the new follower both exceed ``minimum_gap`` and the new
    follower would not need to brake harder than ``max_follower_deceleration`` (by IDM).

    :param snapshot: the traffic state
    :param subject: index of the vehicle that changes lanes
    :param target_lane: the lane it moves into
    :param desired_speed: the new follower's desired speed, for its IDM response [m/s]
    :param minimum_gap: smallest acceptable bumper gap [m]
    :param max_follower_deceleration: largest acceptable deceleration of the new follower [m/s^2, positive]
    :return: whether the gap is safe
    """
    targets = snapshot.lanes if snapshot.target_lanes is None else snapshot.target_lanes
    return bool(
        kinematics.gap_is_safe(
            np.asarray(snapshot.positions, dtype=np.float64),
            np.asarray(snapshot.speeds, dtype=np.float64),
            np.asarray(snapshot.lanes, dtype=np.int64),
            np.asarray(targets, dtype=np.int64),
            subject,
            target_lane,
            desired_speed,
            minimum_gap,
            max_follower_deceleration,
        )
    )


def lane_speeds(snapshot: TrafficSnapshot, layout: RoadLayout) -> dict[int, float]:
    """Speed of the ego's lane and of the existing side lanes, as in the paper.

    A lane's speed is the mean of the speeds of its leader and follower (relative to the ego), a missing
    vehicle counting as the speed limit.

    :param snapshot: the traffic state
    :param layout: the road
    :return: {direction: speed} with direction -1 (left), 0 (ego lane), +1 (right), existing lanes only
    """
    side_speeds = kinematics.lane_speeds(*_arrays(snapshot), snapshot.ego_index, layout.n_lanes, layout.speed_limit)
    pairs = zip((-1, 0, 1), side_speeds, strict=True)
    return {direction: float(speed) for direction, speed in pairs if not np.isnan(speed)}


#: The reward's terms, in the order of the kernels.
REWARD_TERMS = ("speed", "lane_change", "safety", "missed_lane_change")


@dataclass(frozen=True)
class RewardWeights:
    """Weights and thresholds of the paper's reward (built by ``LaneChangeConfig.reward_weights()``).

    :param speed_weight: a1, per m/s of |v - v_des|
    :param lane_change_weight: a2, per unnecessary lane change
    :param safety_weight: a3, per key vehicle closer than ``safety_time_headway``
    :param missed_lane_change_weight: a4, per missed lane change
    :param desired_speed: v_des [m/s]
    :param no_congestion_speed: v_th1: a change above this speed is unnecessary [m/s]
    :param min_speed_advantage: dv_min: a change is unnecessary when v - v_leader is below this [m/s]
    :param safety_time_headway: t_th [s]
    :param crash_penalty: added to the safety cost on a crash
    """

    speed_weight: float
    lane_change_weight: float
    safety_weight: float
    missed_lane_change_weight: float
    desired_speed: float
    no_congestion_speed: float
    min_speed_advantage: float
    safety_time_headway: float
    crash_penalty: float

    def kernel_weights(self) -> tuple[float, ...]:
        """The weights as :func:`kinematics.reward_terms` takes them."""
        return (
            self.speed_weight, self.desired_speed, self.lane_change_weight, self.safety_weight,
            self.safety_time_headway, self.crash_penalty, self.missed_lane_change_weight,
        )  # fmt: skip


def reward_components(
    decision: TrafficSnapshot,
    applied_action: int,
    result: TrafficSnapshot,
    layout: RoadLayout,
    weights: RewardWeights,
    crashed: bool = False,
) -> dict[str, float]:
    """The paper's reward terms, as signed contributions to the reward.

    Speed and safety are measured at the resulting state; the lane-change and missed-lane-change costs judge
    the decision, so they use the state it was taken in. They judge what the vehicle did (``applied_action``): a
    change the road or the safety module turned into keep counts as keep.

    :param decision: the state the action was decided in
    :param applied_action: what the vehicle did (LEFT, KEEP or RIGHT)
    :param result: the state after the step
    :param layout: the road
    :param weights: the reward's weights and thresholds
    :param crashed: whether the ego crashed during the step
    :return: {"speed", "lane_change", "safety", "missed_lane_change"}, summing to the step reward
    """
    allowed = lane_change_allowed(decision, layout)
    road = (float(layout.n_lanes), layout.speed_limit, weights.no_congestion_speed, weights.min_speed_advantage)
    lane_change_cost, missed = kinematics.decision_costs(
        *_arrays(decision), decision.ego_index, allowed[0], allowed[1], int(applied_action), road
    )
    terms = kinematics.reward_terms(
        *_arrays(result), result.ego_index, layout.n_lanes, bool(crashed), lane_change_cost, missed,
        weights.kernel_weights(),
    )  # fmt: skip
    return dict(zip(REWARD_TERMS, map(float, terms), strict=True))


#: A baseline driver maps a snapshot (and the road) to probabilities over (LEFT, KEEP, RIGHT).
BaselineDriver = Callable[[TrafficSnapshot, RoadLayout], np.ndarray]


def paper_baseline(snapshot: TrafficSnapshot, layout: RoadLayout, congestion_speed: float) -> np.ndarray:
    """The paper's human: follow the leader; below ``congestion_speed`` change to an allowed lane, 50/50.

    :param snapshot: the traffic state
    :param layout: the road
    :param congestion_speed: speed below which the driver changes lanes [m/s]
    :return: probabilities over (LEFT, KEEP, RIGHT)
    """
    return kinematics.paper_baseline(snapshot.ego_speed, *lane_change_allowed(snapshot, layout), congestion_speed)


def mobil_baseline(snapshot: TrafficSnapshot, layout: RoadLayout, gain_threshold: float) -> np.ndarray:
    """A MOBIL-style human: change to the allowed side lane whose speed gain exceeds ``gain_threshold``.

    The gain of a side lane is its speed (as in :func:`lane_speeds`) minus the ego lane's; the larger gain wins,
    the left on a tie. Deterministic.

    :param snapshot: the traffic state
    :param layout: the road
    :param gain_threshold: smallest lane-speed gain worth a change [m/s]
    :return: one-hot probabilities over (LEFT, KEEP, RIGHT)
    """
    side_speeds = kinematics.lane_speeds(*_arrays(snapshot), snapshot.ego_index, layout.n_lanes, layout.speed_limit)
    return kinematics.mobil_baseline(side_speeds, *lane_change_allowed(snapshot, layout), gain_threshold)


def _arrays(snapshot: TrafficSnapshot) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(positions, speeds, lanes) in the kernels' dtypes."""
    return (
        np.asarray(snapshot.positions, dtype=np.float64),
        np.asarray(snapshot.speeds, dtype=np.float64),
        np.asarray(snapshot.lanes, dtype=np.int64),
    )
