import dataclasses

import numpy as np
import pytest

from sb3_adherence.envs.lane_change import LaneChangeConfig, LaneChangeEnv
from sb3_adherence.envs.lane_change.logic import KEEP, LEFT, RIGHT, RIGHT_TURN, STRAIGHT
from sb3_adherence.envs.lane_change.renderer import (
    APPLIED_COLOR,
    CRASHED_COLOR,
    EGO_COLOR,
    EGO_VIEW_FRACTION,
    PAINT_COLOR,
    RECOMMENDED_COLOR,
    RIGHT_TURN_COLOR,
    RIGHT_TURN_TINT,
    STOP_LINE_COLOR,
    STOP_LINE_WIDTH,
    STRAIGHT_COLOR,
    TARMAC_COLOR,
    FrameState,
    LaneChangeRenderer,
)

CONFIG = LaneChangeConfig()
WIDTH = CONFIG["lane_width"]


def state(ego_x=100.0, actions=(KEEP, KEEP, KEEP), theta=0.5, crashed_other=False):
    """The ego in lane 0; a straight-goer 20 m ahead in lane 0, a right-turner 10 m ahead in lane 3."""
    x = np.array([ego_x, ego_x + 20.0, ego_x + 10.0])
    lateral = np.array([0.0, 0.0, 3 * WIDTH])
    return FrameState(
        x=x,
        lateral=lateral,
        heading=np.zeros(3),
        destinations=np.array([STRAIGHT, STRAIGHT, RIGHT_TURN]),
        crashed=np.array([False, crashed_other, False]),
        ego_index=0,
        time=12.0,
        ego_speed=10.0,
        ego_lane=0,
        recommended_action=actions[0],
        executed_action=actions[1],
        applied_action=actions[2],
        theta=theta,
    )


def pixel(frame, renderer, frame_state, x, lateral):
    column, row = renderer.road_view(frame_state).point(x, lateral)
    return tuple(frame[int(row), int(column)])


def has_color(frame, color):
    return bool(np.any(np.all(frame.reshape(-1, 3) == color, axis=1)))


@pytest.mark.parametrize("size", [(900, 200), (1200, 300)])
def test_frame_shape_and_dtype(size):
    renderer = LaneChangeRenderer(
        LaneChangeConfig.from_dict({"screen_width": size[0], "screen_height": size[1]}), "rgb_array"
    )
    frame = renderer.render(state())
    assert frame.shape == (size[1], size[0], 3) and frame.dtype == np.uint8
    assert frame.std() > 10  # not a blank frame


def test_recommendation_shows_in_the_panel_and_not_on_the_road():
    renderer = LaneChangeRenderer(CONFIG, "rgb_array")
    left = renderer.render(state(actions=(LEFT, KEEP, KEEP)))
    right = renderer.render(state(actions=(RIGHT, KEEP, KEEP)))
    changed = np.any(left != right, axis=2)
    assert changed.any()
    columns = np.flatnonzero(changed.any(axis=0))
    assert columns.min() >= renderer.panel_rect.left, "the recommendation changed pixels outside the panel"
    assert has_color(left, RECOMMENDED_COLOR)


def test_applied_action_shown_only_when_it_differs_from_the_executed_one():
    renderer = LaneChangeRenderer(CONFIG, "rgb_array")
    assert not has_color(renderer.render(state(actions=(LEFT, RIGHT, RIGHT))), APPLIED_COLOR)
    assert has_color(renderer.render(state(actions=(LEFT, RIGHT, KEEP))), APPLIED_COLOR)


def test_no_actions_after_a_reset():
    renderer = LaneChangeRenderer(CONFIG, "rgb_array")
    frame = renderer.render(state(actions=(None, None, None), theta=None))
    assert not has_color(frame, RECOMMENDED_COLOR)


@pytest.mark.parametrize("ego_x", [-50.0, 0.0, 150.0, 280.0])
def test_vehicles_are_drawn_where_the_view_maps_them(ego_x):
    renderer = LaneChangeRenderer(CONFIG, "rgb_array")
    frame_state = state(ego_x, crashed_other=True)
    frame = renderer.render(frame_state)
    assert pixel(frame, renderer, frame_state, ego_x, 0.0) == EGO_COLOR
    # 1.5 m behind the centre, between the arms of the cross a crashed car carries.
    assert pixel(frame, renderer, frame_state, ego_x + 18.5, 0.0) == CRASHED_COLOR
    assert pixel(frame, renderer, frame_state, ego_x + 10.0, 3 * WIDTH) == RIGHT_TURN_COLOR
    if ego_x == 150.0:  # mid-road the view follows the ego at a fixed place
        column, _ = renderer.road_view(frame_state).point(ego_x, 0.0)
        assert column == pytest.approx(EGO_VIEW_FRACTION * renderer.road_rect.width, abs=1)


def test_straight_traffic_colour():
    renderer = LaneChangeRenderer(CONFIG, "rgb_array")
    frame_state = state()
    frame = renderer.render(frame_state)
    assert pixel(frame, renderer, frame_state, 120.0, 0.0) == STRAIGHT_COLOR


def test_stop_line_in_the_frame_when_the_ego_is_near_it():
    renderer = LaneChangeRenderer(CONFIG, "rgb_array")
    stop = CONFIG["road_length"]
    far, near = state(0.0), state(stop - 25.0)
    column, _ = renderer.road_view(far).point(stop, WIDTH)
    assert column > renderer.road_rect.right  # out of the road view at the start (the overview shows it)
    frame = renderer.render(near)
    assert pixel(frame, renderer, near, stop - STOP_LINE_WIDTH / 2, WIDTH) == STOP_LINE_COLOR
    column, row = renderer.road_view(near).point(stop, WIDTH)
    assert renderer.road_rect.collidepoint(column - 1, row)


def test_bad_input_is_a_clear_error():
    with pytest.raises(ValueError, match="render_mode"):
        LaneChangeRenderer(CONFIG, "video")
    with pytest.raises(ValueError, match="too small"):
        LaneChangeRenderer(LaneChangeConfig.from_dict({"screen_width": 300}), "rgb_array")
    renderer = LaneChangeRenderer(CONFIG, "rgb_array")
    with pytest.raises(ValueError, match="one length"):
        renderer.render(dataclasses.replace(state(), x=np.zeros(2)))
    with pytest.raises(ValueError, match="ego_index"):
        renderer.render(dataclasses.replace(state(), ego_index=3))


def test_env_renders_its_state_and_last_actions():
    env = LaneChangeEnv(render_mode="rgb_array", theta=1.0)
    env.reset(seed=0)
    before = env.render()
    assert before.shape == (CONFIG["screen_height"], CONFIG["screen_width"], 3)
    assert not has_color(before, RECOMMENDED_COLOR)
    env.step(RIGHT)
    after = env.render()
    env.close()
    assert has_color(after, RECOMMENDED_COLOR) and has_color(after, EGO_COLOR)


def test_lane_lines_are_solid_in_the_solid_zone_and_dashed_before_it():
    renderer = LaneChangeRenderer(CONFIG, "rgb_array")
    solid_start = CONFIG["road_length"] - CONFIG["solid_zone_length"]
    frame_state = state(solid_start - 20.0)
    frame = renderer.render(frame_state)
    for boundary in (0.5, 1.5, 2.5):  # between freeway lanes
        def line(offsets, y=boundary * WIDTH):
            return [pixel(frame, renderer, frame_state, solid_start + dx, y) for dx in offsets]

        inside, before = line(np.arange(1.0, 18.0, 0.25)), line(np.arange(-18.0, -1.0, 0.25))
        assert all(color == PAINT_COLOR for color in inside)
        assert PAINT_COLOR in before and any(color in (TARMAC_COLOR, RIGHT_TURN_TINT) for color in before), set(before)


def test_right_turn_lanes_are_tinted():
    renderer = LaneChangeRenderer(CONFIG, "rgb_array")
    frame_state = state(50.0)
    frame = renderer.render(frame_state)
    first_right = CONFIG["lanes_count"] - CONFIG["right_turn_lanes"]
    for lane in range(CONFIG["lanes_count"]):
        # Near the lane's right edge, clear of the painted arrows and labels (the vehicles are elsewhere).
        color = pixel(frame, renderer, frame_state, 75.0, lane * WIDTH + 0.35 * WIDTH)
        assert color == (RIGHT_TURN_TINT if lane >= first_right else TARMAC_COLOR)
