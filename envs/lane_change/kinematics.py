"""The compiled kernels of the traffic: highway-env's vehicle models and the traffic's rules over arrays of vehicles.

Every numba kernel and every constant they read live in this one module: numba's cache is invalidated by a change
of the file a kernel is defined in, not of the files its callees or constants come from.

The models are highway-env's (``IDMVehicle.acceleration``, ``ControlledVehicle.steering_control``,
``Vehicle.step``), written once as numba kernels that loop over all vehicles of a scene, because highway-env's
per-vehicle objects, neighbour searches and pairwise polygon collision checks dominate its run time. Deliberate
differences from highway-env, each checked in ``tests/test_lane_change_fidelity.py``:

- IDM (:func:`idm_acceleration`): the gap is the bumper-to-bumper distance and the dynamic part of the desired
  gap is clipped at 0 (Treiber's definition; highway-env measures centre to centre, its ``DISTANCE_WANTED``
  includes a vehicle length, and it lets the desired gap shrink below the jam distance when the leader is
  faster), the gap is floored at :data:`MIN_IDM_GAP` instead of ``utils.not_zero``'s 0.01, and the parameters are
  the city traffic's (:data:`IDM_PARAMETERS`), not highway-env's freeway ones. The acceleration is clipped to
  [:data:`MAX_BRAKING`, :data:`MAX_ACCELERATION`] (highway-env: +-``ACC_MAX`` = 6 m/s^2).
- Steering (:func:`steering_angle`): straight lanes only (highway-env's lane heading and ``wrap_to_pi`` are the
  identity there), and speeds below :data:`MIN_STEERING_SPEED` count as that speed (highway-env's ``not_zero``
  lets a vehicle at 0.02 m/s steer fully, which turns queued vehicles on the spot).
- Bicycle model (:func:`bicycle_step`): speeds are floored at 0 (IDM's braking never reverses a car; highway-env
  allows down to -40 m/s), and a crashed vehicle stops within one frame (highway-env: decays at -speed m/s^2).
"""

from __future__ import annotations

import numba
import numpy as np

VEHICLE_LENGTH = 5.0  # [m], highway-env's Vehicle.LENGTH
VEHICLE_WIDTH = 2.0  # [m], highway-env's Vehicle.WIDTH
ENTRANCE_LANE = -1
STRAIGHT, RIGHT_TURN = 0, 1  # destinations

#: IDM (a [m/s^2], b [m/s^2], s0 [m], T [s]) of the traffic and of the safety checks: city traffic, softer than
#: highway-env's freeway IDMVehicle (3, 5, 10 m centre to centre, 1.5 s).
IDM_PARAMETERS = (2.0, 3.0, 2.0, 1.2)
IDM_DELTA = 4.0  # IDM's free-road exponent, highway-env's IDMVehicle.DELTA
MIN_IDM_GAP = 0.1  # [m] floor of the gap in IDM's interaction term
MAX_ACCELERATION = 3.0  # [m/s^2] clip of the IDM acceleration
MAX_BRAKING = -8.0  # [m/s^2] clip of the IDM deceleration (an emergency stop)
MIN_DESIRED_SPEED = 0.1  # [m/s] floor of the desired speed in IDM's free-road term
# highway-env's ControlledVehicle lateral controller.
KP_LATERAL = 1.0 / 0.6  # [1/s]
KP_HEADING = 1.0 / 0.2  # [1/s]
MAX_HEADING_COMMAND = np.pi / 4  # [rad]
MAX_STEERING_ANGLE = np.pi / 3  # [rad]
MIN_STEERING_SPEED = 1.0  # [m/s]
# Traffic lane-change rules.
STUCK_SPEED = 1.0  # [m/s] below this speed ...
STUCK_DISTANCE = 15.0  # [m] ... this close to the solid-line zone, in a wrong lane, a driver counts as stuck
MANDATORY_MAX_BRAKING = 4.5  # [m/s^2] braking a mandatory change may impose on the new follower
DISCRETIONARY_MAX_BRAKING = 2.0  # [m/s^2] braking a discretionary change may impose on the new follower


@numba.njit(cache=True)
def idm_acceleration(
    speed: float,
    desired_speed: float,
    gap: float,
    leader_speed: float,
    max_acceleration: float,
    comfortable_deceleration: float,
    minimum_gap: float,
    time_headway: float,
) -> float:
    """Intelligent Driver Model acceleration of one vehicle (an infinite gap means a free road).

    :param speed: the vehicle's speed [m/s]
    :param desired_speed: its desired speed [m/s]
    :param gap: bumper-to-bumper gap to its leader [m]
    :param leader_speed: the leader's speed [m/s]
    :param max_acceleration: IDM a [m/s^2]
    :param comfortable_deceleration: IDM b [m/s^2]
    :param minimum_gap: IDM s0 [m]
    :param time_headway: IDM T [s]
    :return: the acceleration [m/s^2]
    """
    free_road = 1.0 - (max(speed, 0.0) / max(desired_speed, MIN_DESIRED_SPEED)) ** IDM_DELTA
    dynamic = speed * time_headway + speed * (speed - leader_speed) / (
        2.0 * np.sqrt(max_acceleration * comfortable_deceleration)
    )
    desired_gap = minimum_gap + max(dynamic, 0.0)
    return max_acceleration * (free_road - (desired_gap / max(gap, MIN_IDM_GAP)) ** 2)


@numba.njit(cache=True)
def steering_angle(lateral: float, target_lateral: float, heading: float, speed: float) -> float:
    """highway-env's ``ControlledVehicle.steering_control`` toward a straight lane's centre.

    :param lateral: lateral position [m]
    :param target_lateral: the target lane centre's lateral position [m]
    :param heading: heading [rad]
    :param speed: speed [m/s]
    :return: the steering angle [rad]
    """
    speed = max(speed, MIN_STEERING_SPEED)
    lateral_speed = KP_LATERAL * (target_lateral - lateral)
    heading_command = np.arcsin(min(max(lateral_speed / speed, -1.0), 1.0))
    heading_ref = min(max(heading_command, -MAX_HEADING_COMMAND), MAX_HEADING_COMMAND)
    heading_rate = KP_HEADING * (heading_ref - heading)
    slip = np.arcsin(min(max(VEHICLE_LENGTH / 2.0 / speed * heading_rate, -1.0), 1.0))
    steering = np.arctan(2.0 * np.tan(slip))
    return min(max(steering, -MAX_STEERING_ANGLE), MAX_STEERING_ANGLE)


@numba.njit(cache=True)
def bicycle_step(
    x: float, y: float, heading: float, speed: float, acceleration: float, steering: float, dt: float
) -> tuple[float, float, float, float]:
    """highway-env's ``Vehicle.step``: the kinematic bicycle model over one frame.

    :return: the new (x, y, heading, speed)
    """
    beta = np.arctan(0.5 * np.tan(steering))
    new_x = x + speed * np.cos(heading + beta) * dt
    new_y = y + speed * np.sin(heading + beta) * dt
    new_heading = heading + speed * np.sin(beta) / (VEHICLE_LENGTH / 2.0) * dt
    return new_x, new_y, new_heading, max(speed + acceleration * dt, 0.0)


@numba.njit(cache=True)
def vehicle_lanes(lateral: np.ndarray, lane_width: float, n_lanes: int) -> np.ndarray:
    """Lane of each vehicle by its lateral position (lane k's centre at ``k * lane_width``; -1 the entrance)."""
    lanes = np.empty(lateral.size, dtype=np.int64)
    for i in range(lateral.size):
        lanes[i] = min(max(int(np.rint(lateral[i] / lane_width)), ENTRANCE_LANE), n_lanes - 1)
    return lanes


@numba.njit(cache=True)
def gap_is_safe(
    positions: np.ndarray,
    speeds: np.ndarray,
    lanes: np.ndarray,
    target_lanes: np.ndarray,
    subject: int,
    target_lane: int,
    desired_speed: float,
    minimum_gap: float,
    max_follower_deceleration: float,
) -> bool:
    """Whether vehicle ``subject`` can move into ``target_lane`` without a collision or a hard brake behind it.

    A vehicle in the lane or moving into it counts. Safe when the bumper gaps to all of them exceed
    ``minimum_gap`` and the closest one behind would not need to brake harder than ``max_follower_deceleration``
    by IDM (with ``desired_speed``) behind the subject.

    :return: whether the gap is safe
    """
    follower, follower_offset = -1, -np.inf
    for j in range(positions.size):
        if j == subject or (lanes[j] != target_lane and target_lanes[j] != target_lane):
            continue
        offset = positions[j] - positions[subject]
        if abs(offset) - VEHICLE_LENGTH < minimum_gap:
            return False
        if offset < 0.0 and offset > follower_offset:
            follower, follower_offset = j, offset
    if follower < 0:
        return True
    a, b, s0, t = IDM_PARAMETERS
    deceleration = idm_acceleration(
        speeds[follower], desired_speed, -follower_offset - VEHICLE_LENGTH, speeds[subject], a, b, s0, t
    )
    return deceleration >= -max_follower_deceleration


@numba.njit(cache=True)
def acceleration_in_lane(
    positions: np.ndarray, speeds: np.ndarray, lanes: np.ndarray, subject: int, lane: int, desired_speed: float
) -> float:
    """IDM acceleration of ``subject`` behind the closest vehicle ahead of it in ``lane`` (free road if none)."""
    leader, leader_position = -1, np.inf
    for j in range(positions.size):
        if j != subject and lanes[j] == lane and positions[subject] < positions[j] < leader_position:
            leader, leader_position = j, positions[j]
    a, b, s0, t = IDM_PARAMETERS
    if leader < 0:
        return idm_acceleration(speeds[subject], desired_speed, np.inf, 0.0, a, b, s0, t)
    gap = leader_position - positions[subject] - VEHICLE_LENGTH
    return idm_acceleration(speeds[subject], desired_speed, gap, speeds[leader], a, b, s0, t)


@numba.njit(cache=True)
def closest_in_lane(positions: np.ndarray, lanes: np.ndarray, subject: int, lane: int, ahead: bool) -> int:
    """Index of the closest vehicle ahead of (at or past ``subject``'s position) or behind ``subject`` in ``lane``.

    :return: the index, or -1 when there is none (the first of equally close ones)
    """
    best, best_distance = -1, np.inf
    for j in range(positions.size):
        offset = positions[j] - positions[subject]
        if j == subject or lanes[j] != lane or (offset >= 0.0) != ahead:
            continue
        if abs(offset) < best_distance:
            best, best_distance = j, abs(offset)
    return best


@numba.njit(cache=True)
def decide_lane_changes(x, speed, lanes, target, destination, cruise, crashed, waiting, road, limits):
    """Lane-change decisions of the traffic (slot 0, the ego, is skipped), in place on the compacted arrays.

    road = (solid_start, merge_start, merge_end, first_right, n_lanes, period, give_up_time);
    limits = (traffic_min_gap, safety_min_gap, lane_change_gain).
    """
    solid_start, merge_start, merge_end, first_right, n_lanes, period, give_up = road
    traffic_min_gap, safety_min_gap, gain_threshold = limits
    targets_before = target.copy()
    for i in range(1, x.size):
        lane = lanes[i]
        if crashed[i] or target[i] != lane or x[i] >= solid_start:
            continue
        low, high = (first_right, n_lanes) if destination[i] == RIGHT_TURN else (0, first_right)
        wrong = not low <= lane < high
        if lane != ENTRANCE_LANE and wrong and speed[i] < STUCK_SPEED and x[i] > solid_start - STUCK_DISTANCE:
            # Stuck at the solid-line zone in a wrong lane: after a while the driver gives up its route, which
            # also breaks the deadlock of two neighbours waiting to swap lanes.
            waiting[i] += period
            if waiting[i] > give_up:
                destination[i] = STRAIGHT if destination[i] == RIGHT_TURN else RIGHT_TURN
                continue
        if lane == ENTRANCE_LANE:
            if merge_start <= x[i] <= merge_end and gap_is_safe(
                x, speed, lanes, targets_before, i, 0, cruise[i], traffic_min_gap, MANDATORY_MAX_BRAKING
            ):
                target[i] = 0
        elif wrong:
            toward = lane + 1 if lane < low else lane - 1
            if gap_is_safe(
                x, speed, lanes, targets_before, i, toward, cruise[i], traffic_min_gap, MANDATORY_MAX_BRAKING
            ):
                target[i] = toward
        else:
            for candidate in (lane - 1, lane + 1):
                if not low <= candidate < high:
                    continue
                gain = acceleration_in_lane(x, speed, lanes, i, candidate, cruise[i]) - acceleration_in_lane(
                    x, speed, lanes, i, lane, cruise[i]
                )
                if gain > gain_threshold and gap_is_safe(
                    x, speed, lanes, targets_before, i, candidate, cruise[i], safety_min_gap, DISCRETIONARY_MAX_BRAKING
                ):
                    target[i] = candidate
                    break


@numba.njit(cache=True)
def simulate(x, y, speed, heading, target, destination, cruise, crashed, frames, dt, road):
    """Advance the compacted vehicle arrays (index 0 the ego) by ``frames`` frames, in place.

    road = (lane_width, n_lanes, first_right, solid_start, merge_end, slowdown_start, turn_speed, entrance_speed,
    gap_search_factor).
    """
    lane_width, n_lanes, first_right, solid_start, merge_end, slowdown_start, turn_speed, entrance_speed, factor = road
    n = x.size
    a, b, s0, t = IDM_PARAMETERS
    acceleration = np.empty(n)
    steering = np.empty(n)
    for _ in range(frames):
        lanes = vehicle_lanes(y, lane_width, int(n_lanes))
        for i in range(n):
            # Leader: the closest vehicle ahead in the own or target lane, or coming into the own lane.
            gap, leader_speed = np.inf, 0.0
            for j in range(n):
                dx = x[j] - x[i]
                if dx > 0.0 and (lanes[j] == lanes[i] or lanes[j] == target[i] or target[j] == lanes[i]):
                    if dx - VEHICLE_LENGTH < gap:
                        gap, leader_speed = dx - VEHICLE_LENGTH, speed[j]
            # Drivers who still have to reach their destination lanes slow down and stop before the solid zone.
            if destination[i] == RIGHT_TURN:
                searching = target[i] < first_right
            else:
                searching = target[i] >= first_right
            searching = searching and x[i] < solid_start and i != 0
            # Standing obstacles: the end of the entrance lane; the solid zone for traffic not in its lanes.
            obstacle = np.inf
            if lanes[i] == ENTRANCE_LANE and target[i] == ENTRANCE_LANE:
                obstacle = merge_end - x[i] - VEHICLE_LENGTH / 2
            if searching:
                obstacle = min(obstacle, solid_start - x[i] - VEHICLE_LENGTH / 2)
            if obstacle < gap:
                gap, leader_speed = obstacle, 0.0
            desired = cruise[i]
            if lanes[i] == ENTRANCE_LANE:
                desired = min(desired, entrance_speed)
            if i != 0 and destination[i] == RIGHT_TURN and x[i] > slowdown_start:
                desired = min(desired, turn_speed)
            if searching:
                desired *= factor
            if crashed[i]:
                acceleration[i], steering[i] = -speed[i] / dt, 0.0
            else:
                acc = idm_acceleration(speed[i], desired, gap, leader_speed, a, b, s0, t)
                acceleration[i] = min(max(acc, MAX_BRAKING), MAX_ACCELERATION)
                steering[i] = steering_angle(y[i], target[i] * lane_width, heading[i], speed[i])
        for i in range(n):
            x[i], y[i], heading[i], speed[i] = bicycle_step(
                x[i], y[i], heading[i], speed[i], acceleration[i], steering[i], dt
            )
        # Collisions of the ego only: overlapping bounding boxes on a straight road.
        for j in range(1, n):
            if abs(x[j] - x[0]) < VEHICLE_LENGTH and abs(y[j] - y[0]) < VEHICLE_WIDTH:
                crashed[j] = True
                crashed[0] = True
