"""The paper's stretch on CARLA's Town06 as SUMO sees it: edges, lanes and the map to LaneChange-v0's coordinates.

The stretch (see docs/sumo.md): edge ``11`` (curving in from the north) -> ``-65`` -> ``-17`` -> junction ``822``
(where the one-lane entrance ``43`` joins from the left as ``-18``'s fifth lane) -> ``-18`` -> junction ``436``
-> ``-19``, which ends at the signal ``838``: its lanes 0 and 1 turn right only (edge ``33``), lane 2 turns right
or goes straight (``-39``), lane 3 goes straight. From ``-65`` on the road runs straight east, so a position along
it is the x coordinate less :data:`X_START`, the ego's start 300 m before the stop line. SUMO's lane 0 is the
rightmost; LaneChange-v0's lane 0 is the leftmost freeway lane and -1 the entrance lane.
"""

from __future__ import annotations

from importlib import resources

import numpy as np

from sb3_adherence.envs.lane_change.logic import ENTRANCE_LANE, RIGHT_TURN, STRAIGHT

NETWORK_FILE = "Town06.net.xml"
N_LANES = 4
STOP_LINE_X = 337.565  # [m] x coordinate of the end of edge -19 (the stop line)
ROAD_LENGTH = 300.0  # [m] the ego's start to the stop line
X_START = STOP_LINE_X - ROAD_LENGTH  # [m] x coordinate of the ego's start (on edge -65)
# The edges of the straight stretch with the x coordinate of their start and their length; junctions lie between.
STRAIGHT_EDGES = (("-65", 19.675, 38.6025), ("-17", 58.2775, 54.81), ("-18", 151.28, 84.96), ("-19", 278.755, 58.81))
UPSTREAM_EDGE, UPSTREAM_LENGTH = "11", 360.8  # ends at x = 19.675 (junction 65.11 is 0.3 m long)
ENTRANCE_EDGE = "43"
ENTRANCE_LANE_ON_MERGE = 4  # SUMO lane of -18 that the entrance becomes (it leads on to -9, not -19)
RIGHT_EDGE, STRAIGHT_EDGE = "33", "-39"
TRAFFIC_LIGHT = "838"
# Road ids whose vehicles are on the stretch; junction lanes are ':<node>_<n>_<lane>'.
STRETCH_ROADS = {edge for edge, _, _ in STRAIGHT_EDGES} | {":65.17_0", ":822_0", ":436_0"}
ENTRANCE_ROADS = {ENTRANCE_EDGE, ":822_4"}
UPSTREAM_ROADS = {UPSTREAM_EDGE, ":65.11_0"}


def network_path() -> str:
    """The path of the shipped Town06 SUMO network (CARLA's map converted by netconvert; MIT, see data/LICENSE)."""
    return str(resources.files("sb3_adherence.envs.sumo").joinpath("data", NETWORK_FILE))


def route_edges(first_edge: str, destination: int) -> list[str]:
    """The edges from ``first_edge`` (one of the stretch, the upstream or the entrance edge) to the destination.

    :param first_edge: where the vehicle starts
    :param destination: STRAIGHT or RIGHT_TURN
    :return: the route's edge ids
    """
    chain = [UPSTREAM_EDGE, *(edge for edge, _, _ in STRAIGHT_EDGES)]
    edges = [ENTRANCE_EDGE, "-18", "-19"] if first_edge == ENTRANCE_EDGE else chain[chain.index(first_edge) :]
    return [*edges, RIGHT_EDGE if destination == RIGHT_TURN else STRAIGHT_EDGE]


def departure_place(position: float) -> tuple[str, float]:
    """Where a vehicle placed at ``position`` (m from the ego's start, front bumper) departs: (edge, lane position).

    A position inside a junction moves to the nearer end of the edges beside it (SUMO departs on edges only).

    :param position: LaneChange-v0's longitudinal position [m]
    :return: the edge id and the position on it [m]
    """
    x = position + X_START
    if x < STRAIGHT_EDGES[0][1]:
        return UPSTREAM_EDGE, max(UPSTREAM_LENGTH + x - STRAIGHT_EDGES[0][1], 0.0)
    previous_end: tuple[str, float, float] | None = None
    for edge, start, length in STRAIGHT_EDGES:
        if x < start:  # in the junction before this edge
            assert previous_end is not None
            name, end_x, end_length = previous_end
            return (name, end_length) if x - end_x < start - x else (edge, 0.0)
        if x <= start + length:
            return edge, x - start
        previous_end = (edge, start + length, length)
    raise ValueError(f"A vehicle's position {position} m lies past the stop line ({ROAD_LENGTH} m).")


def stop_intervals(zone: tuple[float, ...]) -> list[tuple[str, float, float]]:
    """The parts of ``zone`` on the stretch's edges, where SUMO can stop a vehicle (it cannot inside a junction).

    :param zone: [start, end], LaneChange-v0's longitudinal positions [m]
    :return: (edge, start, end) of each part, in LaneChange-v0's positions, in order
    :raises ValueError: when no part of ``zone`` lies on an edge
    """
    parts = []
    for edge, start_x, length in STRAIGHT_EDGES:
        start, end = max(zone[0], start_x - X_START), min(zone[1], start_x + length - X_START, ROAD_LENGTH)
        if start < end:
            parts.append((edge, start, end))
    if not parts:
        edges = ", ".join(f"[{x - X_START:.1f}, {min(x + length - X_START, ROAD_LENGTH):.1f}]"
                          for _, x, length in STRAIGHT_EDGES if x + length > X_START)  # fmt: skip
        raise ValueError(
            f"Config key 'blocked_zone' {list(zone)} lies inside Town06's junctions, where SUMO cannot stop a vehicle: "
            f"use a zone that overlaps an edge of the stretch ({edges} m)."
        )
    return parts


def uniform_stop_position(zone: tuple[float, ...], rng: np.random.Generator) -> float:
    """A position uniform over the parts of ``zone`` where SUMO can stop a vehicle (:func:`stop_intervals`).

    :param zone: [start, end], LaneChange-v0's longitudinal positions [m]
    :param rng: the episode's generator (one draw)
    :return: the position [m]
    """
    parts = stop_intervals(zone)
    ends = np.cumsum([end - start for _, start, end in parts])
    u = float(rng.uniform(0.0, ends[-1]))
    part = min(int(np.searchsorted(ends, u, side="right")), len(parts) - 1)
    return parts[part][2] - (ends[part] - u)


def reachable_destination(edge: str, lane: int, destination: int) -> int:
    """The destination of a vehicle placed on ``edge`` in ``lane``: its own, unless its lane of -19 cannot reach it.

    On ``-19`` (no room left to change lanes before the stop line) SUMO refuses to insert a vehicle whose lane does
    not lead to its destination: a right-turner in the straight-only lane goes straight, a straight-goer in a
    right-only lane turns right.

    :param edge: the departure edge
    :param lane: LaneChange-v0's lane
    :param destination: STRAIGHT or RIGHT_TURN
    :return: the destination it can reach
    """
    if edge != STRAIGHT_EDGES[-1][0]:
        return destination
    if lane == 0:
        return STRAIGHT
    return RIGHT_TURN if lane >= N_LANES - 2 else destination


def stretch_position(road: str, lane_position: float, x: float) -> float | None:
    """LaneChange-v0's longitudinal position of a vehicle (its front bumper), or None off the stretch.

    :param road: SUMO's road id of the vehicle
    :param lane_position: its position on that lane [m]
    :param x: its x coordinate [m]
    :return: metres from the ego's start (negative behind it), None past the stop line or elsewhere on the map
    """
    if road in STRETCH_ROADS or road in ENTRANCE_ROADS:
        return x - X_START
    if road == UPSTREAM_EDGE:
        return lane_position - UPSTREAM_LENGTH + STRAIGHT_EDGES[0][1] - X_START
    if road in UPSTREAM_ROADS:  # the 0.3 m junction onto -65
        return STRAIGHT_EDGES[0][1] - X_START
    return None


def stretch_lane(road: str, sumo_lane: int) -> int:
    """LaneChange-v0's lane of a vehicle on the stretch (0 leftmost freeway lane, -1 the entrance lane).

    :param road: SUMO's road id (one of the stretch's)
    :param sumo_lane: SUMO's lane index (0 rightmost)
    :return: the lane
    """
    if road in ENTRANCE_ROADS or sumo_lane >= N_LANES:
        return ENTRANCE_LANE
    return N_LANES - 1 - sumo_lane


def sumo_lane(lane: int) -> int:
    """SUMO's lane index of LaneChange-v0's freeway lane ``lane``."""
    return N_LANES - 1 - lane
