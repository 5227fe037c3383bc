"""The compiled kernels of the traffic: highway-env's vehicle models and the traffic's rules over arrays of vehicles.

Every numba kernel and every constant they read live in this one module: numba's cache is invalidated by a change
of the file a kernel is defined in, not of the files its callees or constants come from.

The models are highway-env's (``IDMVehicle.acceleration``, ``ControlledVehicle.steering_control``,
``Vehicle.step``), written once as numba kernels that loop over all vehicles of a scene, because highway-env's
per-vehicle objects, neighbour searches and pairwise polygon collision checks dominate its run time. The deliberate
differences from highway-env are listed in the docs (LaneChange-v0, "Fidelity") and each is checked in
``tests/test_lane_change_fidelity.py``.
"""

from __future__ import annotations

import numba
import numpy as np

VEHICLE_LENGTH = 5.0  # [m], highway-env's Vehicle.LENGTH
VEHICLE_WIDTH = 2.0  # [m], highway-env's Vehicle.WIDTH
ENTRANCE_LANE = -1
INACTIVE_LANE = -1000  # lane of an empty slot of the padded arrays: no lane search ever matches it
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
def idm_acceleration(speed, desired_speed, gap, leader_speed, max_acceleration, comfortable_deceleration,
                     minimum_gap, time_headway):  # fmt: skip
    """Intelligent Driver Model acceleration [m/s^2] of one vehicle (an infinite gap is a free road)."""
    # Speeds [m/s]; gap: bumper to bumper [m]; a, b [m/s^2], s0 [m], T [s] as in IDM.
    free_road = 1.0 - (max(speed, 0.0) / max(desired_speed, MIN_DESIRED_SPEED)) ** IDM_DELTA
    dynamic = speed * time_headway + speed * (speed - leader_speed) / (2.0 * np.sqrt(max_acceleration *
                                                                                     comfortable_deceleration))
    desired_gap = minimum_gap + max(dynamic, 0.0)
    return max_acceleration * (free_road - (desired_gap / max(gap, MIN_IDM_GAP)) ** 2)


@numba.njit(cache=True)
def steering_angle(lateral: float, target_lateral: float, heading: float, speed: float) -> float:
    """highway-env's ``ControlledVehicle.steering_control``: steering angle [rad] toward a straight lane's centre."""
    if lateral == target_lateral and heading == 0.0:
        return 0.0  # on the lane centre, straight: every term below is exactly 0 (a shortcut, same result)
    speed = max(speed, MIN_STEERING_SPEED)
    lateral_speed = KP_LATERAL * (target_lateral - lateral)
    heading_command = np.arcsin(min(max(lateral_speed / speed, -1.0), 1.0))
    heading_ref = min(max(heading_command, -MAX_HEADING_COMMAND), MAX_HEADING_COMMAND)
    heading_rate = KP_HEADING * (heading_ref - heading)
    slip = np.arcsin(min(max(VEHICLE_LENGTH / 2.0 / speed * heading_rate, -1.0), 1.0))
    steering = np.arctan(2.0 * np.tan(slip))
    return min(max(steering, -MAX_STEERING_ANGLE), MAX_STEERING_ANGLE)


@numba.njit(cache=True)
def bicycle_step(x, y, heading, speed, acceleration, steering, dt):
    """highway-env's ``Vehicle.step``, the kinematic bicycle model over one frame: the new (x, y, heading, speed)."""
    if steering == 0.0 and heading == 0.0:  # straight on: cos = 1 and sin = 0 exactly (a shortcut, same result)
        return x + speed * dt, y + 0.0, 0.0, max(speed + acceleration * dt, 0.0)
    beta = np.arctan(0.5 * np.tan(steering))
    new_x = x + speed * np.cos(heading + beta) * dt
    new_y = y + speed * np.sin(heading + beta) * dt
    new_heading = heading + speed * np.sin(beta) / (VEHICLE_LENGTH / 2.0) * dt
    return new_x, new_y, new_heading, max(speed + acceleration * dt, 0.0)


@numba.njit(cache=True)
def gap_is_safe(positions, speeds, lanes, target_lanes, subject, target_lane, desired_speed, minimum_gap,
                max_follower_deceleration):  # fmt: skip
    """Whether vehicle ``subject`` can move into ``target_lane`` without a collision or a hard brake behind it.

    A vehicle in the lane or moving into it counts. Safe when the bumper gaps to all of them exceed
    ``minimum_gap`` and the closest one behind would not need to brake harder than ``max_follower_deceleration``
    by IDM (with ``desired_speed``) behind the subject.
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
    braking = -idm_acceleration(speeds[follower], desired_speed, -follower_offset - VEHICLE_LENGTH, speeds[subject],
                                a, b, s0, t)  # fmt: skip
    return braking <= max_follower_deceleration


@numba.njit(cache=True)
def acceleration_in_lane(positions, speeds, lanes, subject, lane, desired_speed):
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
    """Closest vehicle ahead of (at or past) or behind ``subject`` in ``lane`` (-1: none; the first of equals)."""
    best, best_distance = -1, np.inf
    for j in range(positions.size):
        offset = positions[j] - positions[subject]
        if j == subject or lanes[j] != lane or (offset >= 0.0) != ahead:
            continue
        if abs(offset) < best_distance:
            best, best_distance = j, abs(offset)
    return best


@numba.njit(cache=True)
def scene_lanes(lateral: np.ndarray, active: np.ndarray, lane_width: float, n_lanes: int) -> np.ndarray:
    """Lane of each slot by lateral position (lane k's centre at k * lane_width; -1 entrance; empty: INACTIVE_LANE)."""
    lanes = np.full(lateral.size, INACTIVE_LANE, dtype=np.int64)
    for i in range(lateral.size):
        if active[i]:
            lanes[i] = min(max(int(np.rint(lateral[i] / lane_width)), ENTRANCE_LANE), n_lanes - 1)
    return lanes


@numba.njit(cache=True)
def decide_lane_changes(x, speed, lanes, target, destination, cruise, crashed, waiting, active, road, limits):
    """Lane-change decisions of one scene's traffic (slot 0, the ego, is skipped), in place on its slot arrays."""
    # lanes from scene_lanes; road = (solid_start, merge_start, merge_end, first_right, n_lanes, period,
    # give_up_time); limits = (traffic_min_gap, safety_min_gap, lane_change_gain)
    solid_start, merge_start, merge_end, first_right, n_lanes, period, give_up = road
    traffic_min_gap, safety_min_gap, gain_threshold = limits
    targets_before = np.where(active, target, INACTIVE_LANE)
    for i in range(1, x.size):
        lane = lanes[i]
        if not active[i] or crashed[i] or target[i] != lane or x[i] >= solid_start:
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
            safe = gap_is_safe(x, speed, lanes, targets_before, i, 0, cruise[i], traffic_min_gap, MANDATORY_MAX_BRAKING)
            if merge_start <= x[i] <= merge_end and safe:
                target[i] = 0
        elif wrong:
            toward = lane + 1 if lane < low else lane - 1
            if gap_is_safe(x, speed, lanes, targets_before, i, toward, cruise[i], traffic_min_gap,
                           MANDATORY_MAX_BRAKING):  # fmt: skip
                target[i] = toward
        else:
            for candidate in (lane - 1, lane + 1):
                if not low <= candidate < high:
                    continue
                gain = acceleration_in_lane(x, speed, lanes, i, candidate, cruise[i]) - acceleration_in_lane(
                    x, speed, lanes, i, lane, cruise[i])  # fmt: skip
                limits = cruise[i], safety_min_gap, DISCRETIONARY_MAX_BRAKING
                if gain > gain_threshold and gap_is_safe(x, speed, lanes, targets_before, i, candidate, *limits):
                    target[i] = candidate
                    break


@numba.njit(cache=True)
def simulate(x, y, speed, heading, target, destination, cruise, crashed, active, frames, dt, road):
    """Advance one scene's active slots (slot 0 the ego) by ``frames`` frames, in place."""
    # road = (lane_width, n_lanes, first_right, solid_start, merge_end, slowdown_start, turn_speed, entrance_speed,
    # gap_search_factor)
    lane_width, n_lanes, first_right, solid_start, merge_end, slowdown_start, turn_speed, entrance_speed, factor = road
    n = x.size
    a, b, s0, t = IDM_PARAMETERS
    acceleration = np.empty(n)
    steering = np.empty(n)
    for _ in range(frames):
        lanes = scene_lanes(y, active, lane_width, int(n_lanes))
        for i in range(n):
            if not active[i]:
                continue
            # Leader: the closest vehicle ahead in the own or target lane, or coming into the own lane; not a stopped
            # one (cruise 0: the situations' breakdown) a vehicle moves out from (at rest it could never move over).
            gap, leader_speed = np.inf, 0.0
            for j in range(n):
                dx = x[j] - x[i]
                if active[j] and dx > 0.0 and (lanes[j] == lanes[i] or lanes[j] == target[i] or target[j] == lanes[i]):
                    if dx - VEHICLE_LENGTH < gap and not (cruise[j] == 0.0 and lanes[j] == lanes[i] != target[i]):
                        gap, leader_speed = dx - VEHICLE_LENGTH, speed[j]
            # Drivers who still have to reach their destination lanes slow down and stop before the solid zone.
            searching = (target[i] < first_right) if destination[i] == RIGHT_TURN else (target[i] >= first_right)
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
        for i in np.flatnonzero(active):
            x[i], y[i], heading[i], speed[i] = bicycle_step(x[i], y[i], heading[i], speed[i], acceleration[i],
                                                            steering[i], dt)  # fmt: skip
        # Collisions of the ego only: overlapping bounding boxes on a straight road.
        for j in range(1, n):
            if active[j] and abs(x[j] - x[0]) < VEHICLE_LENGTH and abs(y[j] - y[0]) < VEHICLE_WIDTH:
                crashed[j] = crashed[0] = True


# ----------------------------------------------------------------- decision logic (wrapped by :mod:`.logic`)
LEFT, KEEP, RIGHT = 0, 1, 2
MIN_CLOSING_SPEED = 1e-6  # [m/s] below this closing speed a key vehicle's time headway counts as infinite
LANE_CHANGE_DONE_OFFSET = 0.15  # [lane widths] a lane change is finished this close to the target lane's centre
#: The five key vehicles around the ego, in the order of the kernels and of the observation.
KEY_VEHICLE_NAMES = ("leader", "left_leader", "left_follower", "right_leader", "right_follower")
KEY_IS_LEADER, KEY_LANE_OFFSET = (True, True, False, True, False), (0, -1, -1, 1, 1)
#: The observation's entries, in order: the ego's, each key vehicle's, its lateral offset and solid-zone distance.
OBSERVATION_FIELDS = ("ego_position", "ego_speed", "ego_lane", *(
    f"{name}_{quantity}" for name in KEY_VEHICLE_NAMES for quantity in ("position", "speed", "lane")
), "lateral_offset", "solid_zone_distance")  # fmt: skip
OBS_EGO_POSITION, OBS_EGO_SPEED, OBS_EGO_LANE, OBS_FIRST_KEY_VEHICLE = range(4)  # then 3 entries per key vehicle
OBS_LATERAL_OFFSET, OBS_SOLID_ZONE_DISTANCE = len(OBSERVATION_FIELDS) - 2, len(OBSERVATION_FIELDS) - 1
N_OBSERVATION_FIELDS = len(OBSERVATION_FIELDS)


@numba.njit(cache=True)
def key_vehicles(positions: np.ndarray, lanes: np.ndarray, ego: int, n_lanes: int) -> np.ndarray:
    """Indices of the five key vehicles around ``ego`` (-1 where missing or the side lane does not exist)."""
    keys = np.full(5, -1, dtype=np.int64)
    for row in range(5):
        other = lanes[ego] + KEY_LANE_OFFSET[row]
        if row == 0 or 0 <= other < n_lanes:
            keys[row] = closest_in_lane(positions, lanes, ego, other, KEY_IS_LEADER[row])
    return keys


@numba.njit(cache=True)
def key_vehicle_states(positions, speeds, lanes, ego, n_lanes, virtual_distance):
    """[position, speed, lane] of the five key vehicles, the paper's virtual vehicles filling the gaps."""
    keys = key_vehicles(positions, lanes, ego, n_lanes)
    states = np.empty((5, 3))
    for row in range(5):
        index = keys[row]
        if index >= 0:
            states[row, 0], states[row, 1], states[row, 2] = positions[index], speeds[index], lanes[index]
        else:
            sign = 1.0 if KEY_IS_LEADER[row] else -1.0
            states[row, 0] = positions[ego] + sign * virtual_distance
            states[row, 1], states[row, 2] = speeds[ego], lanes[ego] + KEY_LANE_OFFSET[row]
    return states


@numba.njit(cache=True)
def observation(positions, speeds, lanes, ego, lateral_offset, road, bound, out):
    """The paper's normalized state into the first ``N_OBSERVATION_FIELDS`` entries of ``out`` (float32)."""
    # road = (n_lanes, road_length, solid_start, speed_limit, virtual_distance)
    n_lanes, road_length, solid_start, speed_limit, virtual_distance = road
    lane_scale = max(int(n_lanes) - 1, 1)
    keys = key_vehicle_states(positions, speeds, lanes, ego, int(n_lanes), virtual_distance)
    vector = np.empty(N_OBSERVATION_FIELDS)
    vector[OBS_EGO_POSITION], vector[OBS_EGO_SPEED] = positions[ego] / road_length, speeds[ego] / speed_limit
    vector[OBS_EGO_LANE] = lanes[ego] / lane_scale
    for row in range(5):
        first = OBS_FIRST_KEY_VEHICLE + 3 * row
        vector[first] = (keys[row, 0] - positions[ego]) / virtual_distance
        vector[first + 1] = keys[row, 1] / speed_limit
        vector[first + 2] = keys[row, 2] / lane_scale
    vector[OBS_LATERAL_OFFSET] = lateral_offset
    vector[OBS_SOLID_ZONE_DISTANCE] = max(solid_start - positions[ego], 0.0) / road_length
    for k in range(N_OBSERVATION_FIELDS):
        out[k] = min(max(vector[k], -bound), bound)


@numba.njit(cache=True)
def lane_change_allowed(position, speed, lane, changing, n_lanes, solid_start, duration):
    """(left, right) allowed by the road: no change under way, none into the solid zone, to freeway lanes only."""
    if changing or position + speed * duration >= solid_start:
        return False, False
    return 0 <= lane - 1 < n_lanes, 0 <= lane + 1 < n_lanes


@numba.njit(cache=True)
def mask_action(action: int, allowed_left: bool, allowed_right: bool) -> tuple[int, bool]:
    """(the action, False), or (KEEP, True) for a change the road does not allow."""
    if (action == LEFT and not allowed_left) or (action == RIGHT and not allowed_right):
        return KEEP, True
    return action, False


@numba.njit(cache=True)
def lane_speeds(positions, speeds, lanes, ego, n_lanes, speed_limit):
    """Speeds of the left, own, right lanes (leader and follower mean, a missing one at the limit; NaN: no lane)."""
    out = np.full(3, np.nan)
    for side in range(3):
        lane = lanes[ego] + side - 1
        if side != 1 and not 0 <= lane < n_lanes:
            continue
        leader = closest_in_lane(positions, lanes, ego, lane, True)
        follower = closest_in_lane(positions, lanes, ego, lane, False)
        out[side] = ((speeds[leader] if leader >= 0 else speed_limit) +
                     (speeds[follower] if follower >= 0 else speed_limit)) / 2.0  # fmt: skip
    return out


@numba.njit(cache=True)
def decision_costs(positions, speeds, lanes, ego, allowed_left, allowed_right, applied, road):
    """(unnecessary lane change, missed lane change) costs, judged at the decision."""
    # road = (n_lanes, speed_limit, no_congestion_speed, min_speed_advantage)
    n_lanes, speed_limit, no_congestion, min_advantage = road
    leader = closest_in_lane(positions, lanes, ego, lanes[ego], True)
    leader_speed = speeds[leader] if leader >= 0 else speed_limit
    unnecessary = speeds[ego] > no_congestion or speeds[ego] - leader_speed < min_advantage
    side_speeds = lane_speeds(positions, speeds, lanes, ego, int(n_lanes), speed_limit)
    missed = applied == KEEP and (allowed_left or allowed_right) and speeds[ego] < np.nanmin(side_speeds)
    return (1.0 if applied != KEEP and unnecessary else 0.0), (1.0 if missed else 0.0)


@numba.njit(cache=True)
def safety_cost(positions, speeds, lanes, ego, n_lanes, time_headway):
    """Number of key vehicles within ``time_headway`` of the ego (bumper gap over closing speed)."""
    cost = 0.0
    for index in key_vehicles(positions, lanes, ego, n_lanes):
        if index < 0:
            continue
        gap = max(abs(positions[index] - positions[ego]) - VEHICLE_LENGTH, 0.0)
        closing = abs(speeds[index] - speeds[ego])
        if closing > MIN_CLOSING_SPEED and gap / closing < time_headway:
            cost += 1.0
    return cost


@numba.njit(cache=True)
def reward_terms(positions, speeds, lanes, ego, n_lanes, crashed, lane_change_cost, missed, weights):
    """The paper's reward terms (speed, lane change, safety, missed lane change), the costs from the decision."""
    # weights = (speed, desired speed, lane change, safety weight, safety headway, crash penalty, missed weight)
    speed_weight, desired_speed, change_weight, safety_weight, headway, crash_penalty, missed_weight = weights
    safety = safety_cost(positions, speeds, lanes, ego, n_lanes, headway)
    return (
        -speed_weight * abs(speeds[ego] - desired_speed),
        -change_weight * lane_change_cost,
        -safety_weight * safety - crash_penalty * (1.0 if crashed else 0.0),
        -missed_weight * missed,
    )


@numba.njit(cache=True)
def paper_baseline(speed, allowed_left, allowed_right, congestion_speed):
    """The paper's human: keep, or below ``congestion_speed`` an allowed change, 50/50."""
    probs = np.zeros(3)
    if speed >= congestion_speed or not (allowed_left or allowed_right):
        probs[KEEP] = 1.0
        return probs
    probs[LEFT], probs[RIGHT] = (1.0 if allowed_left else 0.0), (1.0 if allowed_right else 0.0)
    return probs / probs.sum()


@numba.njit(cache=True)
def mobil_baseline(side_speeds, allowed_left, allowed_right, gain_threshold):
    """A MOBIL-style human: the allowed side lane of largest speed gain (the left on a tie), above a threshold."""
    probs = np.zeros(3)
    best, best_gain = KEEP, -np.inf
    for action, allowed in ((LEFT, allowed_left), (RIGHT, allowed_right)):
        gain = side_speeds[action] - side_speeds[1]
        if allowed and gain > best_gain:
            best, best_gain = action, gain
    probs[best if best != KEEP and best_gain > gain_threshold else KEEP] = 1.0
    return probs


# ----------------------------------------------------------------- batches: scene ``e`` is row ``e`` of (N, slots)
#: Indices in the parameter vector of the batch kernels (built by ``ScenarioBatch`` from the config).
(P_LANE_WIDTH, P_N_LANES, P_ROAD_LENGTH, P_SOLID_START, P_SPEED_LIMIT, P_VIRTUAL_DISTANCE, P_CHANGE_DURATION,
 P_SAFETY_CHECK, P_SAFETY_MIN_GAP, P_SAFETY_MAX_DECELERATION, P_NO_CONGESTION, P_MIN_ADVANTAGE, P_HEADWAY,
 P_SPEED_WEIGHT, P_CHANGE_WEIGHT, P_SAFETY_WEIGHT, P_MISSED_WEIGHT, P_CRASH_PENALTY, P_BASELINE_THRESHOLD,
 P_OBSERVATION_BOUND, N_PARAMETERS) = range(21)  # fmt: skip
PAPER_BASELINE, MOBIL_BASELINE = 0, 1  # baseline kinds of the kernels (any other: a Python callable)


@numba.njit(cache=True)
def ego_lane_state(y, target, lanes, lane_width):
    """(ego's lateral offset from its lane centre [lane widths], whether a lane change is under way)."""
    offset = (y[0] - lanes[0] * lane_width) / lane_width
    return offset, target[0] != lanes[0] or abs(offset) > LANE_CHANGE_DONE_OFFSET


@numba.njit(cache=True)
def ego_allowed(x, y, speed, target, active, p):
    """(slot lanes, left allowed, right allowed) of one scene's ego."""
    lanes = scene_lanes(y, active, p[P_LANE_WIDTH], int(p[P_N_LANES]))
    changing = ego_lane_state(y, target, lanes, p[P_LANE_WIDTH])[1]
    allowed = lane_change_allowed(x[0], speed[0], lanes[0], changing, int(p[P_N_LANES]), p[P_SOLID_START],
                                  p[P_CHANGE_DURATION])  # fmt: skip
    return lanes, allowed[0], allowed[1]


@numba.njit(cache=True)
def decide_egos(x, y, speed, target, active, rows, executed, p, outcome, costs):
    """Per scene in ``rows``: what the ego does with the ``executed`` action (masking, safety check), steered."""
    # outcome[e] = (applied, masked, refused, left allowed, right allowed); costs[e] from decision_costs
    for e in np.flatnonzero(rows):
        lanes, left, right = ego_allowed(x[e], y[e], speed[e], target[e], active[e], p)
        applied, masked = mask_action(executed[e], left, right)
        refused, lane = False, lanes[0] + (1 if applied == RIGHT else -1)
        if applied != KEEP and p[P_SAFETY_CHECK] > 0.0:
            targets = np.where(active[e], target[e], INACTIVE_LANE)
            limits = p[P_SPEED_LIMIT], p[P_SAFETY_MIN_GAP], p[P_SAFETY_MAX_DECELERATION]
            if not gap_is_safe(x[e], speed[e], lanes, targets, 0, lane, *limits):
                applied, refused = KEEP, True
        if applied != KEEP:
            target[e, 0] = lane
        outcome[e, 0], outcome[e, 1], outcome[e, 2] = applied, masked, refused
        outcome[e, 3], outcome[e, 4] = left, right
        road = p[P_N_LANES], p[P_SPEED_LIMIT], p[P_NO_CONGESTION], p[P_MIN_ADVANTAGE]
        costs[e, 0], costs[e, 1] = decision_costs(x[e], speed[e], lanes, 0, left, right, applied, road)


@numba.njit(cache=True)
def prepare_entrances(x, y, active, rows, time, next_entrance_time, exit_x, clear_x, lane_width, n_lanes):
    """Per scene in ``rows``: remove traffic past ``exit_x``; whether an entrance vehicle is due and can enter."""
    due = np.zeros(rows.size, dtype=np.bool_)
    for e in np.flatnonzero(rows):
        active[e, 1:] &= x[e, 1:] <= exit_x
        if time[e] >= next_entrance_time[e]:
            lanes = scene_lanes(y[e], active[e], lane_width, n_lanes)
            due[e] = not np.any((lanes == ENTRANCE_LANE) & (x[e] < clear_x))
    return due


@numba.njit(cache=True)
def move_rows(x, y, speed, heading, target, destination, cruise, crashed, waiting, active, rows, decide, frames, dt,
              decide_road, limits, motion_road):  # fmt: skip
    """Per scene in ``rows``: :func:`decide_lane_changes` if ``decide``, then ``frames`` frames of :func:`simulate`."""
    for e in np.flatnonzero(rows):
        if decide:
            lanes = scene_lanes(y[e], active[e], motion_road[0], int(motion_road[1]))
            decide_lane_changes(x[e], speed[e], lanes, target[e], destination[e], cruise[e], crashed[e], waiting[e],
                                active[e], decide_road, limits)  # fmt: skip
        simulate(x[e], y[e], speed[e], heading[e], target[e], destination[e], cruise[e], crashed[e], active[e], frames,
                 dt, motion_road)  # fmt: skip


@numba.njit(cache=True)
def observe_rows(x, y, speed, target, active, crashed, rows, p, score, costs, components, baseline_kind,
                 observations, probs, ego_lanes):  # fmt: skip
    """Per scene in ``rows``: (if ``score``) the reward terms and their sum, the observation, baseline, ego lane."""
    road = p[P_N_LANES], p[P_ROAD_LENGTH], p[P_SOLID_START], p[P_SPEED_LIMIT], p[P_VIRTUAL_DISTANCE]
    weights = (p[P_SPEED_WEIGHT], p[P_SPEED_LIMIT], p[P_CHANGE_WEIGHT], p[P_SAFETY_WEIGHT], p[P_HEADWAY],
               p[P_CRASH_PENALTY], p[P_MISSED_WEIGHT])  # fmt: skip
    n_lanes = int(p[P_N_LANES])
    for e in np.flatnonzero(rows):
        lanes, left, right = ego_allowed(x[e], y[e], speed[e], target[e], active[e], p)
        if score:
            terms = reward_terms(x[e], speed[e], lanes, 0, n_lanes, crashed[e, 0], costs[e, 0], costs[e, 1], weights)
            components[e, 4] = 0.0  # summed from 0, as Python's sum()
            for term in range(4):
                components[e, term] = terms[term]
                components[e, 4] += terms[term]
        offset = ego_lane_state(y[e], target[e], lanes, p[P_LANE_WIDTH])[0]
        observation(x[e], speed[e], lanes, 0, offset, road, p[P_OBSERVATION_BOUND], observations[e])
        ego_lanes[e] = lanes[0]
        if baseline_kind == PAPER_BASELINE:
            probs[e] = paper_baseline(speed[e, 0], left, right, p[P_BASELINE_THRESHOLD])
        elif baseline_kind == MOBIL_BASELINE:
            side_speeds = lane_speeds(x[e], speed[e], lanes, 0, n_lanes, p[P_SPEED_LIMIT])
            probs[e] = mobil_baseline(side_speeds, left, right, p[P_BASELINE_THRESHOLD])
