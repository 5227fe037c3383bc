"""Decision logic of the lane-change environment, free of highway-env objects.

Everything here is computed from a :class:`TrafficSnapshot` (plain numpy arrays of the vehicles' states) and a
:class:`RoadLayout`: the key vehicles and the paper's virtual vehicles, the observation, the action masking, the
safety check of a gap, the reward terms and the baseline drivers. The highway-env side
(:mod:`sb3_adherence.envs.lane_change`) only builds snapshots.

Lanes are numbered as the freeway's lanes from the left: 0 is the leftmost freeway lane, ``n_lanes - 1`` the
rightmost, and :data:`ENTRANCE_LANE` (-1) the entrance lane merging from the left.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

LEFT, KEEP, RIGHT = 0, 1, 2
N_ACTIONS = 3
ENTRANCE_LANE = -1
STRAIGHT, RIGHT_TURN = 0, 1

#: Order of the five key vehicles in :func:`key_vehicles` and in the observation.
KEY_VEHICLE_NAMES = ("leader", "left_leader", "left_follower", "right_leader", "right_follower")

VEHICLE_LENGTH = 5.0  # [m], highway-env's Vehicle.LENGTH


@dataclass(frozen=True)
class RoadLayout:
    """The road geometry the decision logic needs.

    :param n_lanes: number of freeway lanes
    :param lane_width: lane width [m]
    :param road_length: distance from the ego's start (x = 0) to the stop line [m]
    :param solid_zone_length: length of the no-lane-change zone that ends at the stop line [m]
    :param speed_limit: speed limit [m/s]
    :param right_turn_lanes: number of right-turn-only lanes (the rightmost ones)
    """

    n_lanes: int = 4
    lane_width: float = 3.5
    road_length: float = 300.0
    solid_zone_length: float = 45.0
    speed_limit: float = 55.0 / 3.6
    right_turn_lanes: int = 2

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
    """

    positions: np.ndarray
    speeds: np.ndarray
    lanes: np.ndarray
    destinations: np.ndarray
    ego_lateral_offset: float = 0.0
    ego_changing_lane: bool = False
    ego_index: int = 0
    target_lanes: np.ndarray | None = None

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
    offsets = snapshot.positions - snapshot.ego_position
    candidates = snapshot.lanes == lane
    candidates[snapshot.ego_index] = False
    candidates &= offsets >= 0.0 if ahead else offsets < 0.0
    if not candidates.any():
        return -1
    indices = np.flatnonzero(candidates)
    distances = np.abs(offsets[indices])
    return int(indices[np.argmin(distances)])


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
    lane = snapshot.ego_lane
    indices = [neighbour_in_lane(snapshot, lane, ahead=True)]
    for direction in (-1, 1):
        if side_lane_exists(snapshot, layout, direction):
            indices += [
                neighbour_in_lane(snapshot, lane + direction, ahead=True),
                neighbour_in_lane(snapshot, lane + direction, ahead=False),
            ]
        else:
            indices += [-1, -1]
    return np.asarray(indices, dtype=np.int64)


def key_vehicle_states(snapshot: TrafficSnapshot, layout: RoadLayout, virtual_distance: float) -> np.ndarray:
    """States [position, speed, lane] of the five key vehicles, virtual vehicles filling the gaps.

    The paper's virtual vehicle stands ``virtual_distance`` ahead (for a leader) or behind (for a follower) of
    the ego, in the lane it is missing from (which may lie off the road), at the ego's speed.

    :param snapshot: the traffic state
    :param layout: the road
    :param virtual_distance: distance of the virtual vehicles from the ego [m]
    :return: float array of shape (5, 3), absolute positions
    """
    indices = key_vehicles(snapshot, layout)
    lane = snapshot.ego_lane
    key_lanes = (lane, lane - 1, lane - 1, lane + 1, lane + 1)
    is_leader = (True, True, False, True, False)
    states = np.empty((5, 3))
    for row, index in enumerate(indices):
        if index >= 0:
            states[row] = snapshot.positions[index], snapshot.speeds[index], snapshot.lanes[index]
        else:
            sign = 1.0 if is_leader[row] else -1.0
            states[row] = snapshot.ego_position + sign * virtual_distance, snapshot.ego_speed, key_lanes[row]
    return states


#: Length of the observation vector of :func:`observation`.
OBSERVATION_SIZE = 3 + 5 * 3 + 2


def observation(snapshot: TrafficSnapshot, layout: RoadLayout, virtual_distance: float) -> np.ndarray:
    """The paper's state, normalized (see the README for the layout).

    Ego: [position / road_length, speed / speed_limit, lane / (n_lanes - 1)]; each key vehicle:
    [(position - ego position) / virtual_distance, speed / speed_limit, lane / (n_lanes - 1)]; then the ego's
    lateral offset (lane widths) and the distance to the solid-line zone / road_length (0 inside it).
    Values are clipped to [-2, 2].

    :param snapshot: the traffic state
    :param layout: the road
    :param virtual_distance: distance of the virtual vehicles [m], also the relative-position scale
    :return: float32 array of shape (:data:`OBSERVATION_SIZE`,)
    """
    lane_scale = max(layout.n_lanes - 1, 1)
    keys = key_vehicle_states(snapshot, layout, virtual_distance)
    keys[:, 0] = (keys[:, 0] - snapshot.ego_position) / virtual_distance
    keys[:, 1] /= layout.speed_limit
    keys[:, 2] /= lane_scale
    ego = [
        snapshot.ego_position / layout.road_length,
        snapshot.ego_speed / layout.speed_limit,
        snapshot.ego_lane / lane_scale,
    ]
    to_solid_zone = max(layout.solid_zone_start - snapshot.ego_position, 0.0) / layout.road_length
    vector = np.concatenate([ego, keys.ravel(), [snapshot.ego_lateral_offset, to_solid_zone]])
    return np.clip(vector, -2.0, 2.0).astype(np.float32)


def lane_change_allowed(
    snapshot: TrafficSnapshot, layout: RoadLayout, lane_change_duration: float = 2.0
) -> tuple[bool, bool]:
    """Whether a left and a right change are allowed by the road (before any safety check).

    A change is not allowed toward a missing or forbidden lane (the entrance lane), while a change is in
    progress, within the solid-line zone, or into it: a change that would still be under way when the ego
    reaches the zone (at its current speed) counts as one into the zone.

    :param snapshot: the traffic state
    :param layout: the road
    :param lane_change_duration: how long a lane change takes [s]
    :return: (left allowed, right allowed)
    """
    end_of_manoeuvre = snapshot.ego_position + snapshot.ego_speed * lane_change_duration
    if snapshot.ego_changing_lane or end_of_manoeuvre >= layout.solid_zone_start:
        return False, False
    return side_lane_exists(snapshot, layout, -1), side_lane_exists(snapshot, layout, 1)


def mask_action(action: int, allowed: tuple[bool, bool]) -> tuple[int, bool]:
    """Replace a lane change the road does not allow by keep.

    :param action: LEFT, KEEP or RIGHT
    :param allowed: (left allowed, right allowed), from :func:`lane_change_allowed`
    :return: (the action to execute, whether it was masked)
    """
    if (action == LEFT and not allowed[0]) or (action == RIGHT and not allowed[1]):
        return KEEP, True
    return action, False


def idm_acceleration(
    speed: np.ndarray,
    desired_speed: np.ndarray,
    gap: np.ndarray,
    leader_speed: np.ndarray,
    max_acceleration: float = 2.0,
    comfortable_deceleration: float = 3.0,
    minimum_gap: float = 2.0,
    time_headway: float = 1.2,
) -> np.ndarray:
    """Intelligent Driver Model acceleration (vectorized; an infinite gap means a free road).

    :param speed: the vehicles' speeds [m/s]
    :param desired_speed: their desired speeds [m/s]
    :param gap: bumper-to-bumper gaps to their leaders [m]
    :param leader_speed: their leaders' speeds [m/s]
    :param max_acceleration: IDM a [m/s^2]
    :param comfortable_deceleration: IDM b [m/s^2]
    :param minimum_gap: IDM s0 [m]
    :param time_headway: IDM T [s]
    :return: accelerations [m/s^2]
    """
    speed = np.asarray(speed, dtype=np.float64)
    free_road = 1.0 - (np.maximum(speed, 0.0) / np.maximum(desired_speed, 0.1)) ** 4
    closing = speed - leader_speed
    desired_gap = minimum_gap + np.maximum(
        speed * time_headway + speed * closing / (2.0 * np.sqrt(max_acceleration * comfortable_deceleration)), 0.0
    )
    interaction = (desired_gap / np.maximum(gap, 0.1)) ** 2
    return max_acceleration * (free_road - interaction)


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
    offsets = snapshot.positions - snapshot.positions[subject]
    in_lane = snapshot.lanes == target_lane
    if snapshot.target_lanes is not None:
        in_lane |= snapshot.target_lanes == target_lane
    in_lane[subject] = False
    gaps = np.abs(offsets[in_lane]) - VEHICLE_LENGTH
    if gaps.size and gaps.min() < minimum_gap:
        return False
    behind = in_lane & (offsets < 0.0)
    if not behind.any():
        return True
    follower = np.flatnonzero(behind)[np.argmax(offsets[behind])]
    follower_gap = -offsets[follower] - VEHICLE_LENGTH
    deceleration = idm_acceleration(snapshot.speeds[follower], desired_speed, follower_gap, snapshot.speeds[subject])
    return bool(deceleration >= -max_follower_deceleration)


def lane_speeds(snapshot: TrafficSnapshot, layout: RoadLayout) -> dict[int, float]:
    """Speed of the ego's lane and of the existing side lanes, as in the paper.

    A lane's speed is the mean of the speeds of its leader and follower (relative to the ego), a missing
    vehicle counting as the speed limit.

    :param snapshot: the traffic state
    :param layout: the road
    :return: {direction: speed} with direction -1 (left), 0 (ego lane), +1 (right), existing lanes only
    """
    speeds = {}
    for direction in (-1, 0, 1):
        if direction and not side_lane_exists(snapshot, layout, direction):
            continue
        lane = snapshot.ego_lane + direction
        pair = [neighbour_in_lane(snapshot, lane, ahead=True), neighbour_in_lane(snapshot, lane, ahead=False)]
        speeds[direction] = float(np.mean([snapshot.speeds[i] if i >= 0 else layout.speed_limit for i in pair]))
    return speeds


@dataclass(frozen=True)
class RewardWeights:
    """Weights and thresholds of the paper's reward (all are env config keys, see the README).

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

    speed_weight: float = 0.1
    lane_change_weight: float = 1.0
    safety_weight: float = 0.5
    missed_lane_change_weight: float = 1.0
    desired_speed: float = 55.0 / 3.6
    no_congestion_speed: float = 40.0 / 3.6
    min_speed_advantage: float = 1.0
    safety_time_headway: float = 1.5
    crash_penalty: float = 10.0


def reward_components(
    decision: TrafficSnapshot,
    executed_action: int,
    result: TrafficSnapshot,
    layout: RoadLayout,
    weights: RewardWeights,
    lane_change_duration: float = 2.0,
    crashed: bool = False,
) -> dict[str, float]:
    """The paper's reward terms, as signed contributions to the reward.

    Speed and safety are measured at the resulting state; the lane-change and missed-lane-change costs judge
    the decision, so they use the state it was taken in.

    :param decision: the state the action was decided in
    :param executed_action: the action really executed
    :param result: the state after the step
    :param layout: the road
    :param weights: the reward's weights and thresholds
    :param lane_change_duration: how long a lane change takes [s], for the availability of a change
    :param crashed: whether the ego crashed during the step
    :return: {"speed", "lane_change", "safety", "missed_lane_change"}, summing to the step reward
    """
    speed_cost = abs(result.ego_speed - weights.desired_speed)

    leader = neighbour_in_lane(decision, decision.ego_lane, ahead=True)
    leader_speed = decision.speeds[leader] if leader >= 0 else layout.speed_limit
    unnecessary = decision.ego_speed > weights.no_congestion_speed or (
        decision.ego_speed - leader_speed < weights.min_speed_advantage
    )
    lane_change_cost = float(executed_action != KEEP and unnecessary)

    indices = key_vehicles(result, layout)
    indices = indices[indices >= 0]
    gaps = np.maximum(np.abs(result.positions[indices] - result.ego_position) - VEHICLE_LENGTH, 0.0)
    closing = np.abs(result.speeds[indices] - result.ego_speed)
    with np.errstate(divide="ignore"):
        headways = np.where(closing > 1e-6, gaps / np.maximum(closing, 1e-6), np.inf)
    safety_cost = float(np.count_nonzero(headways < weights.safety_time_headway))

    speeds = lane_speeds(decision, layout)
    can_change = any(lane_change_allowed(decision, layout, lane_change_duration))
    missed = executed_action == KEEP and can_change and decision.ego_speed < min(speeds.values())
    return {
        "speed": -weights.speed_weight * speed_cost,
        "lane_change": -weights.lane_change_weight * lane_change_cost,
        "safety": -weights.safety_weight * safety_cost - weights.crash_penalty * float(crashed),
        "missed_lane_change": -weights.missed_lane_change_weight * float(missed),
    }


#: A baseline driver maps a snapshot (and the road) to probabilities over (LEFT, KEEP, RIGHT).
BaselineDriver = Callable[[TrafficSnapshot, RoadLayout], np.ndarray]


def paper_baseline(
    snapshot: TrafficSnapshot, layout: RoadLayout, congestion_speed: float, lane_change_duration: float = 2.0
) -> np.ndarray:
    """The paper's human: follow the leader; below ``congestion_speed`` change to an allowed lane, 50/50.

    :param snapshot: the traffic state
    :param layout: the road
    :param congestion_speed: speed below which the driver changes lanes [m/s]
    :param lane_change_duration: how long a lane change takes [s]
    :return: probabilities over (LEFT, KEEP, RIGHT)
    """
    probs = np.zeros(N_ACTIONS)
    allowed = lane_change_allowed(snapshot, layout, lane_change_duration)
    if snapshot.ego_speed >= congestion_speed or not any(allowed):
        probs[KEEP] = 1.0
        return probs
    probs[LEFT], probs[RIGHT] = float(allowed[0]), float(allowed[1])
    return probs / probs.sum()


def mobil_baseline(
    snapshot: TrafficSnapshot, layout: RoadLayout, gain_threshold: float, lane_change_duration: float = 2.0
) -> np.ndarray:
    """A MOBIL-style human: change to the allowed side lane whose speed gain exceeds ``gain_threshold``.

    The gain of a side lane is its speed (as in :func:`lane_speeds`) minus the ego lane's; the larger gain wins,
    the left on a tie. Deterministic.

    :param snapshot: the traffic state
    :param layout: the road
    :param gain_threshold: smallest lane-speed gain worth a change [m/s]
    :param lane_change_duration: how long a lane change takes [s]
    :return: one-hot probabilities over (LEFT, KEEP, RIGHT)
    """
    probs = np.zeros(N_ACTIONS)
    allowed = lane_change_allowed(snapshot, layout, lane_change_duration)
    speeds = lane_speeds(snapshot, layout)
    gains = {
        action: speeds[direction] - speeds[0]
        for action, direction, ok in ((LEFT, -1, allowed[0]), (RIGHT, 1, allowed[1]))
        if ok
    }
    best = max(gains, key=lambda action: (gains[action], -action), default=KEEP)
    probs[best if best != KEEP and gains[best] > gain_threshold else KEEP] = 1.0
    return probs
