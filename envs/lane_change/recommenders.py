"""Recommenders that need no learning: constant advice, and the scripted rules of the scenario check.

Each reads the env's own state and layout, so it needs no training; the benchmarks evaluate each as a method
(``benchmarks.runner.specs.RULE_METHODS``, by the names of :data:`RULES`) at every theta they use, next to the
learned recommenders and on the same episodes, so that every learned result stands next to the best rule.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym

from sb3_adherence.envs.lane_change.kinematics import VEHICLE_LENGTH
from sb3_adherence.envs.lane_change.logic import (
    KEEP,
    LEFT,
    RIGHT,
    RoadLayout,
    TrafficSnapshot,
    lane_change_allowed,
    lane_speeds,
    neighbour_in_lane,
)

Recommender = Callable[[TrafficSnapshot, RoadLayout], int]


def leave_merge_lane_early(snapshot: TrafficSnapshot, layout: RoadLayout) -> int:
    """Move from the leftmost lane (where the entrance merges) to the second lane, stay in the straight lanes."""
    if snapshot.ego_lane == 0:
        return RIGHT
    if snapshot.ego_lane >= layout.n_lanes - layout.right_turn_lanes:
        return LEFT
    return KEEP


def fastest_straight_lane(snapshot: TrafficSnapshot, layout: RoadLayout) -> int:
    """Go to the faster of the adjacent lanes that lead straight on; back left out of the right-turn lanes."""
    straight_lanes = layout.destination_lanes(0)
    if snapshot.ego_lane not in straight_lanes:
        return LEFT
    return faster_adjacent_lane(snapshot, layout, straight_lanes)


def faster_adjacent_lane(snapshot: TrafficSnapshot, layout: RoadLayout, lanes: tuple[int, ...]) -> int:
    """The allowed change to the fastest adjacent lane among ``lanes`` if 0.5 m/s faster than the own, else KEEP."""
    speeds = lane_speeds(snapshot, layout)
    allowed = lane_change_allowed(snapshot, layout)
    best, best_speed = KEEP, speeds[0] + 0.5
    for action, direction, ok in ((LEFT, -1, allowed[0]), (RIGHT, 1, allowed[1])):
        if ok and snapshot.ego_lane + direction in lanes and speeds.get(direction, -1.0) > best_speed:
            best, best_speed = action, speeds[direction]
    return best


def stay_in_straight_lanes(snapshot: TrafficSnapshot, layout: RoadLayout) -> int:
    """Keep, except back left out of the right-turn lanes."""
    return LEFT if snapshot.ego_lane >= layout.n_lanes - layout.right_turn_lanes else KEEP


#: The scripted recommenders of the scenario check (``benchmarks.scenario_check``).
RECOMMENDERS: dict[str, Recommender] = {
    "leave_merge_lane_early": leave_merge_lane_early,
    "fastest_straight_lane": fastest_straight_lane,
    "stay_in_straight_lanes": stay_in_straight_lanes,
}


# ----------------------------------------------------------------- rules of LaneChangeSituations-v0
#: The late rule heads for its destination's lanes this far before the solid-line zone, per lane change to go, plus
#: :data:`LATE_MARGIN`: a change takes ~30 m at 55 km/h (2 s), and a driver who follows half the time needs a few.
LATE_DISTANCE_PER_CHANGE = 50.0  # [m]
LATE_MARGIN = 30.0  # [m]


def open_destination_lanes(snapshot: TrafficSnapshot, layout: RoadLayout) -> tuple[int, ...]:
    """The lanes of the ego's destination, without the blocked one while the stopped vehicle is ahead."""
    lanes = layout.destination_lanes(snapshot.ego_destination)
    if snapshot.blocked_lane is None or snapshot.blocked_position <= snapshot.ego_position:
        return lanes
    return tuple(lane for lane in lanes if lane != snapshot.blocked_lane) or lanes


def toward(lane: int, lanes: tuple[int, ...]) -> int:
    """The change toward the nearest of ``lanes`` (KEEP when ``lane`` is one of them)."""
    if lane in lanes:
        return KEEP
    return RIGHT if min(lanes, key=lambda candidate: abs(candidate - lane)) > lane else LEFT


def go_to_destination_lanes(snapshot: TrafficSnapshot, layout: RoadLayout) -> int:
    """Go to the lanes of the ego's destination now (the left two straight on, the right two to turn), keep there."""
    return toward(snapshot.ego_lane, layout.destination_lanes(snapshot.ego_destination))


def avoid_blocked_lane(snapshot: TrafficSnapshot, layout: RoadLayout) -> int:
    """Go to the destination's lanes now, but out of (and not into) the blocked lane while the block is ahead."""
    return toward(snapshot.ego_lane, open_destination_lanes(snapshot, layout))


def fastest_destination_lane(snapshot: TrafficSnapshot, layout: RoadLayout) -> int:
    """:func:`avoid_blocked_lane`; within those lanes, the faster adjacent one (as :func:`fastest_straight_lane`)."""
    lanes = open_destination_lanes(snapshot, layout)
    if snapshot.ego_lane not in lanes:
        return toward(snapshot.ego_lane, lanes)
    return faster_adjacent_lane(snapshot, layout, lanes)


def destination_lanes_late(snapshot: TrafficSnapshot, layout: RoadLayout) -> int:
    """Keep (out of the blocked lane) until the destination's lanes must be reached, then go there.

    "Must": closer to the solid-line zone than :data:`LATE_DISTANCE_PER_CHANGE` per change to go plus
    :data:`LATE_MARGIN`. Stays out of the slow right-turn queue as long as it can.
    """
    lanes = open_destination_lanes(snapshot, layout)
    changes = min(abs(lane - snapshot.ego_lane) for lane in lanes)
    blocked_ahead = snapshot.blocked_lane == snapshot.ego_lane and snapshot.blocked_position > snapshot.ego_position
    distance = layout.solid_zone_start - snapshot.ego_position
    if changes and (blocked_ahead or distance < LATE_DISTANCE_PER_CHANGE * changes + LATE_MARGIN):
        return toward(snapshot.ego_lane, lanes)
    return KEEP


def destination_outer_lane(snapshot: TrafficSnapshot, layout: RoadLayout) -> int:
    """Go to the destination's outermost open lane (the leftmost straight on, the rightmost to turn) and stay there.

    The paper's driver changes lanes on its own when slow (50/50 left or right), and the right-turn queue is slow:
    from the outermost lane one such change still leaves the ego in a lane of its destination.
    """
    lanes = open_destination_lanes(snapshot, layout)
    return toward(snapshot.ego_lane, (min(lanes) if snapshot.ego_destination == 0 else max(lanes),))


#: The time to collision below which :func:`destination_outer_lane_ttc` advises no change: chosen on the selection
#: episodes among 1, 2 and 3 s (docs/situations.md). The driver's safety check passes a change whose bumper gap
#: exceeds 2 m, and one behind a slower leader 8 m ahead still ends in its back.
MIN_TIME_TO_COLLISION = 1.0  # [s]


def change_too_close(snapshot: TrafficSnapshot, action: int) -> bool:
    """Whether ``action`` is a change toward a leader the ego would reach within :data:`MIN_TIME_TO_COLLISION`.

    The time to collision is the bumper gap to the new lane's leader over the closing speed (none if it is faster).
    """
    if action == KEEP:
        return False
    leader = neighbour_in_lane(snapshot, snapshot.ego_lane + (1 if action == RIGHT else -1), ahead=True)
    if leader < 0:
        return False
    gap = snapshot.positions[leader] - snapshot.ego_position - VEHICLE_LENGTH
    return bool(closing_within(gap, snapshot.ego_speed - snapshot.speeds[leader], MIN_TIME_TO_COLLISION))


def closing_within(gap: Any, closing: Any, time_to_collision: float) -> Any:
    """Whether a leader ``gap`` [m] ahead, approached at ``closing`` [m/s], is reached within ``time_to_collision``.

    The gap is bumper to bumper, the time in seconds; arrays elementwise. The one definition of "too close" of the
    rules and of AdherenceDQN's shield (``benchmarks.variants``).
    """
    return (closing > 0) & (gap < time_to_collision * closing)


def destination_outer_lane_ttc(snapshot: TrafficSnapshot, layout: RoadLayout) -> int:
    """:func:`destination_outer_lane`, but keep while its change would bring the new lane's leader too close."""
    action = destination_outer_lane(snapshot, layout)
    return KEEP if change_too_close(snapshot, action) else action


#: The scripted recommenders of the situations (LaneChangeSituations-v0): what an engineer would write knowing the
#: destination and the stopped vehicle (``benchmarks.runner.specs.SITUATION_RULE_METHODS``).
SITUATION_RECOMMENDERS: dict[str, Recommender] = {
    "go_to_destination_lanes": go_to_destination_lanes,
    "avoid_blocked_lane": avoid_blocked_lane,
    "fastest_destination_lane": fastest_destination_lane,
    "destination_lanes_late": destination_lanes_late,
    "destination_outer_lane": destination_outer_lane,
    "destination_outer_lane_ttc": destination_outer_lane_ttc,
}


def constant(action: int) -> Recommender:
    """The recommender of ``action`` whatever the traffic."""
    return lambda snapshot, layout: action


#: Every recommender that needs no learning, by method name: constant advice (in LaneChange-v0 the ego starts in the
#: leftmost lane, so "left" means "stay in the leftmost lane"), then the scripted ones (of both scenarios).
RULES: dict[str, Recommender] = {
    "constant_left": constant(LEFT),
    "constant_keep": constant(KEEP),
    "constant_right": constant(RIGHT),
    **RECOMMENDERS,
    **SITUATION_RECOMMENDERS,
}


def rule_policy(recommender: Recommender, env: gym.Env) -> Callable[[Any], int]:
    """``recommender`` as a policy of ``env`` (observation -> action), read from the env's state at each step."""
    lane_change = env.unwrapped
    return lambda observation: recommender(lane_change.snapshot(), lane_change.layout)
