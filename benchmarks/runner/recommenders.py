"""Recommenders that need no learning: constant advice, and the scripted rules of the scenario check.

Each reads the env's own state and layout, so it needs no training; the benchmarks evaluate each as a method
(:data:`~benchmarks.runner.specs.RULE_METHODS`, by the names of :data:`RULES`) at every theta they use, next to the
learned recommenders and on the same episodes, so that every learned result stands next to the best rule.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym

from sb3_adherence.envs.lane_change.logic import (
    KEEP,
    LEFT,
    RIGHT,
    RoadLayout,
    TrafficSnapshot,
    lane_change_allowed,
    lane_speeds,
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
    speeds = lane_speeds(snapshot, layout)
    allowed = lane_change_allowed(snapshot, layout)
    best, best_speed = KEEP, speeds[0] + 0.5
    for action, direction, ok in ((LEFT, -1, allowed[0]), (RIGHT, 1, allowed[1])):
        if ok and snapshot.ego_lane + direction in straight_lanes and speeds.get(direction, -1.0) > best_speed:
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


def constant(action: int) -> Recommender:
    """The recommender of ``action`` whatever the traffic."""
    return lambda snapshot, layout: action


#: Every recommender that needs no learning, by method name: constant advice (the ego starts in the leftmost lane,
#: so "left" means "stay in the leftmost lane"), then the scripted ones.
RULES: dict[str, Recommender] = {
    "constant_left": constant(LEFT),
    "constant_keep": constant(KEEP),
    "constant_right": constant(RIGHT),
    **RECOMMENDERS,
}


def rule_policy(recommender: Recommender, env: gym.Env) -> Callable[[Any], int]:
    """``recommender`` as a policy of ``env`` (observation -> action), read from the env's state at each step."""
    lane_change = env.unwrapped
    return lambda observation: recommender(lane_change.snapshot(), lane_change.layout)
