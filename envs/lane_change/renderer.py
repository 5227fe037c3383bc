"""Drawing LaneChange-v0 frames with highway-env's road and vehicle graphics.

The env hands one :class:`FrameState` (plain values) per frame to :class:`LaneChangeRenderer`; nothing here
reads the env. Ego green, straight traffic light blue, right-turners orange, white stop line; the magenta arrow
(above the ego) is the recommendation, the cyan one (below) the executed action.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import pygame
from highway_env.envs.common.graphics import EnvViewer
from highway_env.road.lane import LineType, StraightLane
from highway_env.road.road import Road, RoadNetwork
from highway_env.vehicle.kinematics import Vehicle
from highway_env.vehicle.objects import Obstacle

from sb3_adherence.envs.lane_change.config import KMH, LaneChangeConfig
from sb3_adherence.envs.lane_change.logic import KEEP, LEFT, RIGHT, RIGHT_TURN, VEHICLE_LENGTH
from sb3_adherence.envs.lane_change.traffic import EXIT_DISTANCE

EGO_COLOR = (50, 200, 0)
STRAIGHT_COLOR = (100, 200, 255)
RIGHT_TURN_COLOR = (255, 170, 0)
RECOMMENDED_ARROW_COLOR = (255, 0, 255)
EXECUTED_ARROW_COLOR = (0, 255, 255)
STOP_LINE_COLOR = (255, 255, 255)
ARROW_SIDE_OFFSET = 1.2  # [m] the recommendation's arrow left of the ego's centre line, the executed one right
ARROW_LENGTH = 10.0  # [m]


@dataclass(frozen=True)
class FrameState:
    """Everything one frame needs, as plain values.

    :param x: [m] longitudinal positions of all vehicles (ego start x = 0, stop line at road_length)
    :param lateral: [m] lateral positions; freeway lane k's centre at k * lane_width, the entrance lane (-1) at
        -lane_width; grows to the right
    :param heading: [rad]
    :param destinations: 0 straight, 1 right-turn
    :param crashed: bool per vehicle
    :param ego_index: index of the ego
    :param time: [s] since reset
    :param ego_speed: [m/s]
    :param ego_lane: the ego's lane
    :param recommended_action: last step's, None right after reset
    :param executed_action: last step's human action, None right after reset
    :param applied_action: last step's vehicle action, None right after reset
    :param theta: the compliance that applied at the last step, None right after reset
    """

    x: np.ndarray
    lateral: np.ndarray
    heading: np.ndarray
    destinations: np.ndarray
    crashed: np.ndarray
    ego_index: int
    time: float
    ego_speed: float
    ego_lane: int
    recommended_action: int | None
    executed_action: int | None
    applied_action: int | None
    theta: float | None


class _Scene:
    """What highway-env's ``EnvViewer`` reads from an env: config, road, the vehicle to follow, no action type."""

    action_type = None
    observation_type = None

    def __init__(self, config: dict[str, Any], road: Road) -> None:
        self.config = config
        self.road = road
        self.vehicle: Vehicle | None = None

    def close(self) -> None:
        """EnvViewer calls this when the window is closed."""


class LaneChangeRenderer:
    """Draws frames of LaneChange-v0.

    :param config: the env's config
    :param render_mode: "rgb_array" or "human"
    """

    def __init__(self, config: LaneChangeConfig, render_mode: str) -> None:
        self.config = config
        self.render_mode = render_mode
        self.scene = _Scene(config.as_dict(), _make_road(config))
        self.viewer: EnvViewer | None = None

    def render(self, state: FrameState) -> np.ndarray | None:
        """Draw one frame.

        :param state: what to draw
        :return: an RGB array in "rgb_array" mode, else None
        """
        if self.viewer is None:
            self.viewer = EnvViewer(self.scene)
        self._sync_vehicles(state)
        self.viewer.display()
        surface = self.viewer.sim_surface
        width, n_lanes = self.config.lane_width, self.config.lanes_count
        stop = self.config.road_length
        pygame.draw.line(
            surface,
            STOP_LINE_COLOR,
            surface.vec2pix([stop, -width / 2]),
            surface.vec2pix([stop, (n_lanes - 0.5) * width]),
            3,
        )
        if state.recommended_action is not None:
            ego = (state.x[state.ego_index], state.lateral[state.ego_index])
            self._draw_arrow(surface, ego, state.recommended_action, -ARROW_SIDE_OFFSET, RECOMMENDED_ARROW_COLOR)
            self._draw_arrow(surface, ego, state.executed_action, ARROW_SIDE_OFFSET, EXECUTED_ARROW_COLOR)
        if not self.viewer.offscreen:
            self.viewer.screen.blit(surface, (0, 0))
            pygame.display.flip()
            self.viewer.handle_events()
        if self.render_mode == "rgb_array":
            return self.viewer.get_image()
        return None

    def close(self) -> None:
        """Close the window."""
        if self.viewer is not None:
            self.viewer.close()
            self.viewer = None

    def _sync_vehicles(self, state: FrameState) -> None:
        road = self.scene.road
        road.vehicles = []
        for i in range(state.x.size):
            vehicle = Vehicle(road, [state.x[i], state.lateral[i]], float(state.heading[i]), 0.0)
            vehicle.crashed = bool(state.crashed[i])
            if i == state.ego_index:
                vehicle.color = EGO_COLOR
                self.scene.vehicle = vehicle
            else:
                vehicle.color = RIGHT_TURN_COLOR if state.destinations[i] == RIGHT_TURN else STRAIGHT_COLOR
            road.vehicles.append(vehicle)

    def _draw_arrow(
        self, surface: Any, ego: tuple[float, float], action: int, side: float, color: tuple[int, int, int]
    ) -> None:
        # An arrow from the ego's front, pointing forward (keep) or toward the lane it names.
        lateral = {LEFT: -self.config.lane_width, KEEP: 0.0, RIGHT: self.config.lane_width}[action]
        start = np.array([ego[0] + VEHICLE_LENGTH / 2, ego[1] + side])
        end = start + np.array([ARROW_LENGTH, lateral])
        pygame.draw.line(surface, color, surface.vec2pix(start), surface.vec2pix(end), 4)
        direction = (end - start) / np.linalg.norm(end - start)
        normal = np.array([-direction[1], direction[0]])
        head = [end + direction * 2.0, end + normal * 1.5, end - normal * 1.5]
        pygame.draw.polygon(surface, color, [surface.vec2pix(p) for p in head])


def _make_road(cfg: LaneChangeConfig) -> Road:
    """highway-env's road of the scenario: freeway lanes, the entrance lane and the obstacle at its end."""
    width, n_lanes = cfg.lane_width, cfg.lanes_count
    start = -cfg.entrance_upstream_length
    solid_start = cfg.road_length - cfg.solid_zone_length
    stop = cfg.road_length
    limit = cfg.speed_limit
    c, s, n = LineType.CONTINUOUS_LINE, LineType.STRIPED, LineType.NONE
    network = RoadNetwork()
    for lane in range(n_lanes):
        y = lane * width
        left = c if lane == 0 else n
        right = c if lane == n_lanes - 1 else s
        for x0, x1, nodes, lines in (
            (start, cfg.merge_zone_start, ("a", "b"), [left, right]),
            (cfg.merge_zone_start, cfg.merge_zone_end, ("b", "c"), [s if lane == 0 else n, right]),
            (cfg.merge_zone_end, solid_start, ("c", "d"), [left, right]),
            (solid_start, stop + EXIT_DISTANCE, ("d", "e"), [left, c]),
        ):
            network.add_lane(*nodes, StraightLane([x0, y], [x1, y], width=width, line_types=lines, speed_limit=limit))
    entrance_speed = cfg.entrance_speed_kmh * KMH
    for nodes, x0, x1, lines in (
        (("j", "k"), start, cfg.merge_zone_start, [c, c]),
        (("k", "c"), cfg.merge_zone_start, cfg.merge_zone_end, [c, n]),
    ):
        network.add_lane(
            *nodes,
            StraightLane(
                [x0, -width], [x1, -width], width=width, line_types=lines, forbidden=True, speed_limit=entrance_speed
            ),
        )
    road = Road(network=network, record_history=cfg.show_trajectories)
    road.objects.append(Obstacle(road, [cfg.merge_zone_end, -width]))
    return road
