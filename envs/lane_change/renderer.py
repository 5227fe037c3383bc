"""Frames of LaneChange-v0 a person can read, drawn with pygame from plain values (:class:`FrameState`).

A frame has three parts:

- the **road view** (top left) follows the ego at a zoom where the road fills the view's height: freeway lanes
  (right-turn lanes tinted orange with painted right-turn arrows, straight lanes with straight arrows), dashed
  lane lines that turn solid in the no-lane-change zone before the stop line, the white stop line marked STOP,
  the cross street behind it, and the entrance lane on the left with its merge zone (tinted blue, dashed
  separator) ending in a barrier;
- the **overview** (bottom strip) shows the whole road, all vehicles and the road view's window;
- the **panel** (right) holds the text (time, speed, lane, distance to the stop line, theta) and three labelled
  arrows: recommended, executed (what the human did) and applied (what the vehicle did, shown when it differs).

Vehicles: the ego green with a white outline, straight-goers blue, right-turners orange, crashed vehicles red
with a cross. World coordinates: ``x`` along the road (ego start 0, stop line at ``road_length``), ``lateral``
across it (freeway lane k's centre at ``k * lane_width``, the entrance lane at ``-lane_width``, growing to the
right, which is down on the screen).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pygame

from sb3_adherence.envs.lane_change.config import MS_TO_KMH, LaneChangeConfig
from sb3_adherence.envs.lane_change.kinematics import VEHICLE_LENGTH, VEHICLE_WIDTH
from sb3_adherence.envs.lane_change.logic import KEEP, LEFT, RIGHT, RIGHT_TURN, TrafficSnapshot
from sb3_adherence.envs.lane_change.traffic import EXIT_DISTANCE

Color = tuple[int, int, int]

# Layout of the frame.
PANEL_WIDTH_FRACTION = 0.26  # share of the frame's width taken by the text panel on the right
MIN_PANEL_WIDTH = 210  # [px]
OVERVIEW_HEIGHT_FRACTION = 0.2  # share of the frame's height taken by the overview strip
MIN_OVERVIEW_HEIGHT = 30  # [px]
EGO_VIEW_FRACTION = 0.3  # the ego's horizontal place in the road view, from its left edge
VERGE = 1.0  # [m] of grass shown beside the road in the road view
MIN_VIEW_LENGTH = 60.0  # [m] of road the view shows at least (caps the zoom of tall frames)

# Road paint and geometry of the marks, in metres.
LINE_WIDTH = 0.15  # [m] lane line
SOLID_LINE_WIDTH = 0.25  # [m] lane line in the solid zone, a little bolder so that it reads as a rule
STOP_LINE_WIDTH = 0.6  # [m]
DASH_LENGTH, DASH_PERIOD = 3.0, 9.0  # [m] painted dash and dash + gap
ARROW_SPACING = 50.0  # [m] between painted lane arrows, counted back from the stop line
ARROW_LENGTH, ARROW_HALF_WIDTH = 5.0, 0.9  # [m] painted lane arrow and half its head's width
ARROW_SHAFT_HALF_WIDTH = 0.12  # [m]
TURN_ARROW_DROP = 0.2  # [m] right of the lane centre where a right-turn arrow's head starts
TEXT_GAP = 1.0  # [m] between a road text and the mark it labels
FIRST_ARROW_BEFORE_STOP = 10.0  # [m] from the stop line back to the last painted arrow
CROSS_STREET_WIDTH = 14.0  # [m] the cross street past the stop line (drawn only)
BARRIER_LENGTH = 1.0  # [m] the red and white barrier ending the entrance lane
WORLD_TEXT_HEIGHT = 0.45  # road text height, in lane widths

# Colours (RGB).
GRASS_COLOR: Color = (70, 110, 60)
TARMAC_COLOR: Color = (85, 85, 90)
RIGHT_TURN_TINT: Color = (125, 100, 70)
MERGE_TINT: Color = (70, 90, 125)
CROSS_STREET_COLOR: Color = (75, 75, 80)
PAINT_COLOR: Color = (235, 235, 235)
STOP_LINE_COLOR: Color = (255, 255, 255)
BARRIER_COLORS: tuple[Color, Color] = ((220, 40, 40), (255, 255, 255))
EGO_COLOR: Color = (50, 200, 0)
EGO_OUTLINE_COLOR: Color = (255, 255, 255)
STRAIGHT_COLOR: Color = (100, 200, 255)
RIGHT_TURN_COLOR: Color = (255, 170, 0)
CRASHED_COLOR: Color = (230, 30, 30)
OUTLINE_COLOR: Color = (25, 25, 25)
WINDSCREEN_COLOR: Color = (40, 50, 60)
VIEW_WINDOW_COLOR: Color = (255, 230, 0)
PANEL_COLOR: Color = (30, 32, 38)
TEXT_COLOR: Color = (235, 235, 235)
DIM_TEXT_COLOR: Color = (150, 150, 160)
RECOMMENDED_COLOR: Color = (255, 0, 255)
EXECUTED_COLOR: Color = (0, 230, 230)
APPLIED_COLOR: Color = (255, 220, 60)

ACTION_NAMES = {LEFT: "left", KEEP: "keep", RIGHT: "right"}
RENDER_MODES = ("rgb_array", "human")


@dataclass(frozen=True)
class FrameState:
    """Everything one frame needs, as plain values.

    :param x: longitudinal positions of all vehicles [m] (ego start x = 0, stop line at ``road_length``)
    :param lateral: lateral positions [m]; freeway lane k's centre at ``k * lane_width``, the entrance lane (-1)
        at ``-lane_width``; grows to the right
    :param heading: headings [rad] (0 along the road, positive turning right)
    :param destinations: 0 straight, 1 right turn
    :param crashed: whether each vehicle has crashed
    :param ego_index: index of the ego in the arrays
    :param time: time since the reset [s]
    :param ego_speed: the ego's speed [m/s]
    :param ego_lane: the ego's lane
    :param recommended_action: last step's recommendation (0 left, 1 keep, 2 right), None right after a reset
    :param executed_action: what the human did at the last step
    :param applied_action: what the vehicle did (keep where the road or the safety module overrode a change)
    :param theta: the compliance that applied at the last step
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


def snapshot_frame(snapshot: TrafficSnapshot, lane_width: float, time: float, crashed: bool,
                   actions: tuple[int | None, int | None, int | None], theta: float | None) -> FrameState:  # fmt: skip
    """The frame of a snapshot (a simulator that knows positions and lanes only, e.g. SUMO): headings 0.

    :param snapshot: the traffic state (the ego first)
    :param lane_width: [m]
    :param time: time since the reset [s]
    :param crashed: whether the ego has crashed
    :param actions: last step's (recommended, executed, applied) action, Nones right after a reset
    :param theta: the compliance that applied at the last step
    :return: the frame
    """
    n = snapshot.positions.size
    ego = np.arange(n) == snapshot.ego_index
    recommended, executed, applied = actions
    return FrameState(
        x=snapshot.positions.copy(),
        lateral=(snapshot.lanes + np.where(ego, snapshot.ego_lateral_offset, 0.0)) * lane_width,
        heading=np.zeros(n), destinations=snapshot.destinations.copy(),
        crashed=ego if crashed else np.zeros(n, dtype=bool), ego_index=snapshot.ego_index, time=time,
        ego_speed=snapshot.ego_speed, ego_lane=snapshot.ego_lane, recommended_action=recommended,
        executed_action=executed, applied_action=applied, theta=theta,
    )  # fmt: skip


@dataclass(frozen=True)
class _View:
    """An axis-aligned map from world metres to the pixels of a rectangle of the frame.

    :param rect: the pixel rectangle
    :param x0: world x at the rectangle's left edge [m]
    :param y0: world lateral position at its top edge [m]
    :param sx: horizontal scale [px/m]
    :param sy: vertical scale [px/m]
    """

    rect: pygame.Rect
    x0: float
    y0: float
    sx: float
    sy: float

    def point(self, x: float, y: float) -> tuple[float, float]:
        """Pixel of a world point."""
        return self.rect.left + (x - self.x0) * self.sx, self.rect.top + (y - self.y0) * self.sy

    def box(self, x0: float, x1: float, y0: float, y1: float, min_px: int = 1) -> pygame.Rect:
        """Pixel rectangle of a world rectangle, at least ``min_px`` wide and high."""
        (left, top), (right, bottom) = self.point(x0, y0), self.point(x1, y1)
        left, top = round(left), round(top)
        return pygame.Rect(left, top, max(round(right) - left, min_px), max(round(bottom) - top, min_px))


class LaneChangeRenderer:
    """Draws :class:`FrameState` objects of LaneChange-v0 (see the module docstring for what each mark means).

    :param config: the env config (road geometry and ``screen_width`` x ``screen_height``)
    :param render_mode: "rgb_array" (frames returned as arrays) or "human" (a window)
    """

    def __init__(self, config: LaneChangeConfig, render_mode: str) -> None:
        if render_mode not in RENDER_MODES:
            raise ValueError(f"render_mode must be one of {RENDER_MODES}, got {render_mode!r}.")
        self.config = config
        self.render_mode = render_mode
        width, height = int(config["screen_width"]), int(config["screen_height"])
        if width < 2 * MIN_PANEL_WIDTH or height < 3 * MIN_OVERVIEW_HEIGHT:
            raise ValueError(
                f"screen_width x screen_height = {width} x {height} is too small for the road view and the panel: "
                f"use at least {2 * MIN_PANEL_WIDTH} x {3 * MIN_OVERVIEW_HEIGHT} px."
            )
        self.size = (width, height)
        panel_width = max(MIN_PANEL_WIDTH, round(PANEL_WIDTH_FRACTION * width))
        overview_height = max(MIN_OVERVIEW_HEIGHT, round(OVERVIEW_HEIGHT_FRACTION * height))
        self.road_rect = pygame.Rect(0, 0, width - panel_width, height - overview_height)
        self.overview_rect = pygame.Rect(0, self.road_rect.bottom, self.road_rect.width, overview_height)
        self.panel_rect = pygame.Rect(self.road_rect.right, 0, panel_width, height)
        cfg = self.config
        self._lane_width = float(cfg["lane_width"])
        # Lateral extent of the road: the entrance lane's left edge to the rightmost lane's right edge.
        self._top = -1.5 * self._lane_width
        self._bottom = (cfg["lanes_count"] - 0.5) * self._lane_width
        self._start = -float(cfg["entrance_upstream_length"])
        self._end = float(cfg["road_length"]) + EXIT_DISTANCE
        span = self._bottom - self._top + 2 * VERGE
        self._scale = min(self.road_rect.height / span, self.road_rect.width / MIN_VIEW_LENGTH)
        pygame.font.init()
        self._fonts: dict[int, pygame.font.Font] = {}
        self._text_size = int(np.clip(min(height // 12, panel_width // 14), 12, 28))
        self._surface = pygame.Surface(self.size)
        self._screen: pygame.Surface | None = None

    # ----------------------------------------------------------------- public API
    def road_view(self, state: FrameState) -> _View:
        """The map from world metres to the road view's pixels for this state (it follows the ego).

        :param state: the frame's state
        :return: the view; ``view.point(x, lateral)`` is the pixel (column, row) of a world point
        """
        rect, scale = self.road_rect, self._scale
        length = rect.width / scale
        x0 = float(state.x[state.ego_index]) - EGO_VIEW_FRACTION * length
        x0 = min(max(x0, self._start - VERGE), max(self._end - length, self._start - VERGE))
        y0 = (self._top + self._bottom) / 2 - rect.height / scale / 2  # road centred vertically
        return _View(rect, x0, y0, scale, scale)

    def render(self, state: FrameState) -> np.ndarray | None:
        """Draw a frame.

        :param state: the vehicles and the last step's actions
        :return: the RGB frame (H, W, 3) uint8 in "rgb_array" mode, None in "human" mode
        """
        _check_state(state)
        surface = self._surface
        view = self.road_view(state)
        surface.set_clip(view.rect)
        self._draw_road(surface, view, detailed=True)
        self._draw_vehicles(surface, view, state, min_px=1)
        overview = self._overview_view()
        surface.set_clip(self.overview_rect)
        self._draw_road(surface, overview, detailed=False)
        self._draw_vehicles(surface, overview, state, min_px=3)
        window = overview.box(view.x0, view.x0 + view.rect.width / view.sx, self._top, self._bottom)
        pygame.draw.rect(surface, VIEW_WINDOW_COLOR, window.inflate(0, 4), 1)
        surface.set_clip(None)
        self._draw_panel(surface, state)
        if self.render_mode == "human":
            if self._screen is None:
                pygame.display.init()
                pygame.display.set_caption("LaneChange-v0")
                self._screen = pygame.display.set_mode(self.size)
            self._screen.blit(surface, (0, 0))
            pygame.display.flip()
            pygame.event.pump()
            return None
        return np.ascontiguousarray(np.transpose(pygame.surfarray.array3d(surface), (1, 0, 2)), dtype=np.uint8)

    def close(self) -> None:
        """Close the window (in "human" mode)."""
        if self._screen is not None:
            pygame.display.quit()
            self._screen = None

    # ----------------------------------------------------------------- road
    def _overview_view(self) -> _View:
        rect = self.overview_rect.inflate(0, -6)  # a small margin so the window outline stays visible
        sx = rect.width / (self._end - self._start)
        sy = rect.height / (self._bottom - self._top)
        return _View(rect, self._start, self._top, sx, sy)

    def _draw_road(self, surface: pygame.Surface, view: _View, detailed: bool) -> None:
        cfg, w = self.config, self._lane_width
        n, stop = int(cfg["lanes_count"]), float(cfg["road_length"])
        solid_start = stop - float(cfg["solid_zone_length"])
        merge_start, merge_end = float(cfg["merge_zone_start"]), float(cfg["merge_zone_end"])
        first_right = n - int(cfg["right_turn_lanes"])
        surface.fill(GRASS_COLOR, surface.get_clip())
        left_edge, right_edge = -0.5 * w, self._bottom
        fill = [
            (TARMAC_COLOR, self._start, self._end, left_edge, right_edge),
            (TARMAC_COLOR, self._start, merge_end, self._top, left_edge),
            (MERGE_TINT, merge_start, merge_end, self._top, left_edge),
            (RIGHT_TURN_TINT, self._start, stop, (first_right - 0.5) * w, right_edge),
            (CROSS_STREET_COLOR, stop + STOP_LINE_WIDTH, stop + CROSS_STREET_WIDTH, -1e3, 1e3),
        ]
        for color, x0, x1, y0, y1 in fill:
            surface.fill(color, view.box(x0, x1, y0, y1))
        after = stop + CROSS_STREET_WIDTH  # the lanes go on past the cross street
        # (y, [(x0, x1, dashed)]) for every painted line.
        lines = [
            (self._top, [(self._start, merge_end, False)]),
            (left_edge, [(self._start, merge_start, False), (merge_start, merge_end, True), (merge_end, stop, False)]),
            (left_edge, [(after, self._end, False)]),
            (right_edge, [(self._start, stop, False), (after, self._end, False)]),
        ]
        for lane in range(n - 1):
            segments = [(self._start, solid_start, True), (solid_start, stop, False), (after, self._end, True)]
            lines.append(((lane + 0.5) * w, segments))
        for y, segments in lines:
            for x0, x1, dashed in segments:
                bold = not dashed and solid_start <= x0 < stop and left_edge < y < right_edge
                width = SOLID_LINE_WIDTH if bold else LINE_WIDTH
                self._paint_line(surface, view, y, x0, x1, dashed and detailed, width)
        surface.fill(STOP_LINE_COLOR, view.box(stop - STOP_LINE_WIDTH, stop, left_edge, right_edge, min_px=2))
        barrier = view.box(merge_end, merge_end + BARRIER_LENGTH, self._top, left_edge, min_px=2)
        for stripe in range(4):
            part = barrier.copy()
            part.height = max(barrier.height // 4, 1)
            part.top = barrier.top + stripe * barrier.height // 4
            surface.fill(BARRIER_COLORS[stripe % 2], part)
        if detailed:
            self._paint_marks(surface, view, n, first_right, stop, solid_start, merge_start)

    def _paint_line(
        self, surface: pygame.Surface, view: _View, y: float, x0: float, x1: float, dashed: bool, width: float
    ) -> None:
        if not dashed:
            surface.fill(PAINT_COLOR, view.box(x0, x1, y - width / 2, y + width / 2))
            return
        # Dashes fixed to the world, so that they pass by as the ego drives.
        left = max(x0, view.x0 - DASH_PERIOD)
        right = min(x1, view.x0 + view.rect.width / view.sx + DASH_PERIOD)
        dash = np.floor(left / DASH_PERIOD) * DASH_PERIOD
        while dash < right:
            start, end = max(dash, x0), min(dash + DASH_LENGTH, x1)
            if end > start:
                surface.fill(PAINT_COLOR, view.box(start, end, y - width / 2, y + width / 2))
            dash += DASH_PERIOD

    def _paint_marks(
        self,
        surface: pygame.Surface,
        view: _View,
        n_lanes: int,
        first_right: int,
        stop: float,
        solid_start: float,
        merge_start: float,
    ) -> None:
        """Lane arrows and road text of the road view."""
        w = self._lane_width
        font = self._font(max(8, round(WORLD_TEXT_HEIGHT * w * view.sy)))
        for tip in self._arrow_tips(stop):
            for lane in range(n_lanes):
                self._paint_arrow(surface, view, tip, lane * w, turn=lane >= first_right)
        texts = [("STOP", stop - 2 * TEXT_GAP, lane * w, True) for lane in range(n_lanes)]
        texts += [("NO LANE CHANGE", solid_start + TEXT_GAP, lane * w, False) for lane in (0, n_lanes - 1)]
        texts += [("MERGE", merge_start + TEXT_GAP, -w, False), ("ENTRANCE", self._start + TEXT_GAP, -w, False)]
        # A label behind each right-turn arrow.
        texts += [
            ("RIGHT TURN", tip - ARROW_LENGTH - TEXT_GAP, lane * w, True)
            for tip in self._arrow_tips(stop)
            for lane in range(first_right, n_lanes)
        ]
        for text, x, y, right_aligned in texts:
            image = font.render(text, True, PAINT_COLOR)
            px, py = view.point(x, y)
            rect = image.get_rect(midright=(px, py)) if right_aligned else image.get_rect(midleft=(px, py))
            surface.blit(image, rect)

    def _arrow_tips(self, stop: float) -> np.ndarray:
        """Where the painted lane arrows end: every :data:`ARROW_SPACING` back from just before the stop line."""
        last = stop - FIRST_ARROW_BEFORE_STOP
        return last - ARROW_SPACING * np.arange(int((last - ARROW_LENGTH - self._start) // ARROW_SPACING) + 1)

    def _paint_arrow(self, surface: pygame.Surface, view: _View, tip: float, y: float, turn: bool) -> None:
        """A painted lane arrow ending at ``tip``: straight, or bending to the right for a right-turn lane."""
        shaft, half, drop = 0.15 * ARROW_LENGTH, ARROW_SHAFT_HALF_WIDTH, TURN_ARROW_DROP
        base = tip - ARROW_LENGTH
        if turn:
            # A shaft along the lane, then a head pointing to the right (down on the screen).
            elbow = tip - 0.35 * ARROW_LENGTH
            parts = [
                [(base, y - half), (elbow + half, y - half), (elbow + half, y + drop), (elbow - half, y + drop),
                 (elbow - half, y + half), (base, y + half)],
                [(elbow - ARROW_HALF_WIDTH, y + drop), (elbow + ARROW_HALF_WIDTH, y + drop), (elbow, y + drop + shaft)],
            ]
        else:
            parts = [
                [(base, y - half), (tip - shaft, y - half), (tip - shaft, y + half), (base, y + half)],
                [(tip - shaft, y - ARROW_HALF_WIDTH), (tip, y), (tip - shaft, y + ARROW_HALF_WIDTH)],
            ]
        for polygon in parts:
            pygame.draw.polygon(surface, PAINT_COLOR, [view.point(px, py) for px, py in polygon])

    # ----------------------------------------------------------------- vehicles
    def _draw_vehicles(self, surface: pygame.Surface, view: _View, state: FrameState, min_px: int) -> None:
        order = [i for i in range(len(state.x)) if i != state.ego_index] + [state.ego_index]  # the ego on top
        for i in order:
            x, y, heading = float(state.x[i]), float(state.lateral[i]), float(state.heading[i])
            is_ego = i == state.ego_index
            if state.crashed[i]:
                color = CRASHED_COLOR
            elif is_ego:
                color = EGO_COLOR
            else:
                color = RIGHT_TURN_COLOR if state.destinations[i] == RIGHT_TURN else STRAIGHT_COLOR
            if min_px > 1:  # the overview: a box of at least a few pixels
                box = view.box(x - VEHICLE_LENGTH / 2, x + VEHICLE_LENGTH / 2, y - 0.4 * self._lane_width,
                               y + 0.4 * self._lane_width, min_px=min_px + 2 * is_ego)
                surface.fill(color, box)
                if is_ego:
                    pygame.draw.rect(surface, EGO_OUTLINE_COLOR, box.inflate(2, 2), 1)
                continue
            body = _car_polygon(view, x, y, heading, 0.0, 1.0)
            pygame.draw.polygon(surface, color, body)
            pygame.draw.polygon(surface, WINDSCREEN_COLOR, _car_polygon(view, x, y, heading, 0.6, 0.8))
            pygame.draw.polygon(surface, EGO_OUTLINE_COLOR if is_ego else OUTLINE_COLOR, body, 2 if is_ego else 1)
            if state.crashed[i]:
                pygame.draw.line(surface, OUTLINE_COLOR, body[0], body[2], 2)
                pygame.draw.line(surface, OUTLINE_COLOR, body[1], body[3], 2)

    # ----------------------------------------------------------------- panel
    def _font(self, size: int) -> pygame.font.Font:
        if size not in self._fonts:
            self._fonts[size] = pygame.font.Font(None, size)
        return self._fonts[size]

    def _draw_panel(self, surface: pygame.Surface, state: FrameState) -> None:
        rect = self.panel_rect
        surface.fill(PANEL_COLOR, rect)
        font, small = self._font(self._text_size + 4), self._font(self._text_size)
        margin = max(6, rect.width // 30)
        left, y = rect.left + margin, rect.top + margin
        to_stop = float(self.config["road_length"]) - float(state.x[state.ego_index])
        to_stop = max(to_stop, 0.0)
        theta = "-" if state.theta is None else f"{state.theta:.2f}"
        crashed = bool(state.crashed[state.ego_index])
        lines = [
            (font, f"t {state.time:5.1f} s   {state.ego_speed * MS_TO_KMH:3.0f} km/h", TEXT_COLOR),
            (small, f"lane {self._lane_name(state.ego_lane)}" + ("   CRASHED" * crashed), TEXT_COLOR),
            (small, f"stop line {to_stop:.0f} m   theta {theta}", TEXT_COLOR),
        ]
        for line_font, text, color in lines:
            surface.blit(line_font.render(text, True, color), (left, y))
            y += line_font.get_linesize()
        x = left  # a legend of the vehicle colours
        for name, color in (("ego", EGO_COLOR), ("straight", STRAIGHT_COLOR), ("right turn", RIGHT_TURN_COLOR)):
            swatch = pygame.Rect(x, y + small.get_linesize() // 4, small.get_linesize() // 2, small.get_linesize() // 2)
            surface.fill(color, swatch)
            image = small.render(name, True, DIM_TEXT_COLOR)
            surface.blit(image, (swatch.right + 3, y))
            x = swatch.right + 3 + image.get_width() + margin
        y += small.get_linesize()
        rows = [("recommended", state.recommended_action, RECOMMENDED_COLOR),
                ("executed", state.executed_action, EXECUTED_COLOR)]
        if state.applied_action != state.executed_action:
            rows.append(("applied", state.applied_action, APPLIED_COLOR))
        # Room for three rows always, so that the rows keep their places when "applied" comes and goes.
        icon = max(12, min((rect.bottom - y - margin) // 3 - 4, rect.width // 6))
        for label, action, color in rows:
            y += 4
            box = pygame.Rect(left, y, icon, icon)
            pygame.draw.rect(surface, DIM_TEXT_COLOR, box, 1)
            if action is not None:
                _draw_action_icon(surface, box.inflate(-4, -4), action, color)
            name = "-" if action is None else ACTION_NAMES[action]
            image = font.render(f"{label}: {name}", True, DIM_TEXT_COLOR if action is None else color)
            surface.blit(image, image.get_rect(midleft=(box.right + margin, box.centery)))
            y += icon

    def _lane_name(self, lane: int) -> str:
        if lane < 0:
            return "entrance"
        first_right = int(self.config["lanes_count"]) - int(self.config["right_turn_lanes"])
        return f"{lane} ({'right turn' if lane >= first_right else 'straight'})"


def _car_polygon(view: _View, x: float, y: float, heading: float, front0: float, front1: float) -> list:
    """Pixel corners of the part of a car from ``front0`` to ``front1`` of its length (0 rear, 1 front)."""
    forward = np.array([np.cos(heading), np.sin(heading)])
    side = np.array([-forward[1], forward[0]]) * VEHICLE_WIDTH / 2
    rear = np.array([x, y]) - forward * VEHICLE_LENGTH / 2
    a, b = rear + forward * VEHICLE_LENGTH * front0, rear + forward * VEHICLE_LENGTH * front1
    return [view.point(*p) for p in (a - side, b - side, b + side, a + side)]


def _draw_action_icon(surface: pygame.Surface, box: pygame.Rect, action: int, color: Color) -> None:
    """An arrow in the road view's directions: keep points forward (right), left up-right, right down-right."""
    start = (box.left, box.centery)
    inset = box.height // 6  # keeps the diagonal arrows' heads inside the box
    end = {LEFT: (box.right, box.top + inset), KEEP: box.midright, RIGHT: (box.right, box.bottom - inset)}[action]
    direction = np.subtract(end, start).astype(float)
    direction /= np.linalg.norm(direction)
    normal = np.array([-direction[1], direction[0]])
    head = 0.35 * box.width
    neck = np.asarray(end) - direction * head
    pygame.draw.line(surface, color, start, neck, max(2, box.width // 7))
    pygame.draw.polygon(surface, color, [tuple(end), tuple(neck + normal * head / 2), tuple(neck - normal * head / 2)])


def _check_state(state: FrameState) -> None:
    """Raise a ValueError when the arrays of a frame state do not line up."""
    arrays = {name: np.asarray(getattr(state, name)) for name in ("x", "lateral", "heading", "destinations", "crashed")}
    lengths = {name: array.shape for name, array in arrays.items()}
    if len(set(lengths.values())) != 1 or arrays["x"].ndim != 1:
        raise ValueError(f"FrameState arrays must be 1-d and of one length (one entry per vehicle), got {lengths}.")
    if not 0 <= state.ego_index < arrays["x"].size:
        raise ValueError(f"FrameState.ego_index {state.ego_index} is not an index of its {arrays['x'].size} vehicles.")
