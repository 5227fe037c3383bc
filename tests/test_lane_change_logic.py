import numpy as np
import pytest

from sb3_adherence.envs.lane_change.config import LaneChangeConfig
from sb3_adherence.envs.lane_change.logic import (
    KEEP,
    LEFT,
    OBSERVATION_SIZE,
    RIGHT,
    TrafficSnapshot,
    gap_is_safe,
    key_vehicle_states,
    key_vehicles,
    lane_change_allowed,
    mask_action,
    mobil_baseline,
    observation,
    paper_baseline,
    reward_components,
)

LAYOUT = LaneChangeConfig().layout()
WEIGHTS = LaneChangeConfig().reward_weights()


def snapshot(vehicles, ego_changing_lane=False):
    """vehicles: list of (position, speed, lane); the first is the ego."""
    array = np.asarray(vehicles, dtype=float)
    return TrafficSnapshot(
        positions=array[:, 0],
        speeds=array[:, 1],
        lanes=array[:, 2].astype(int),
        destinations=np.zeros(len(vehicles), dtype=int),
        ego_changing_lane=ego_changing_lane,
    )


def test_virtual_vehicles_at_left_edge():
    state = snapshot([(50.0, 10.0, 0), (80.0, 8.0, 0), (60.0, 9.0, 1), (30.0, 9.0, 1)])
    assert key_vehicles(state, LAYOUT).tolist() == [1, -1, -1, 2, 3]
    keys = key_vehicle_states(state, LAYOUT, virtual_distance=100.0)
    np.testing.assert_allclose(keys[1], [150.0, 10.0, -1])  # left leader: far ahead, at ego speed
    np.testing.assert_allclose(keys[2], [-50.0, 10.0, -1])  # left follower: far behind


def test_virtual_vehicles_at_right_edge_and_missing_leader():
    state = snapshot([(50.0, 12.0, 3), (20.0, 9.0, 2)])
    keys = key_vehicle_states(state, LAYOUT, virtual_distance=100.0)
    np.testing.assert_allclose(keys[0], [150.0, 12.0, 3])  # no leader in the ego lane
    np.testing.assert_allclose(keys[2], [20.0, 9.0, 2])  # a real left follower
    np.testing.assert_allclose(keys[3:], [[150.0, 12.0, 4], [-50.0, 12.0, 4]])


def test_observation_shape_and_normalization():
    state = snapshot([(150.0, LAYOUT.speed_limit, 1)])
    obs = observation(state, LAYOUT, 100.0)
    assert obs.shape == (OBSERVATION_SIZE,) and obs.dtype == np.float32
    assert obs[0] == pytest.approx(0.5) and obs[1] == pytest.approx(1.0) and obs[2] == pytest.approx(1 / 3)
    assert obs[3] == pytest.approx(1.0)  # virtual leader at +virtual_distance


def test_masking_at_edges_and_in_solid_zone():
    assert lane_change_allowed(snapshot([(0.0, 10.0, 0)]), LAYOUT) == (False, True)
    assert lane_change_allowed(snapshot([(0.0, 10.0, 3)]), LAYOUT) == (True, False)
    assert lane_change_allowed(snapshot([(0.0, 10.0, 1)]), LAYOUT) == (True, True)
    in_zone = snapshot([(LAYOUT.solid_zone_start + 1.0, 10.0, 1)])
    assert lane_change_allowed(in_zone, LAYOUT) == (False, False)
    # A change that would still be under way at the zone counts as one into it.
    entering = snapshot([(LAYOUT.solid_zone_start - 15.0, 10.0, 1)])
    assert LAYOUT.lane_change_duration == 2.0 and lane_change_allowed(entering, LAYOUT) == (False, False)
    assert lane_change_allowed(snapshot([(0.0, 10.0, 1)], ego_changing_lane=True), LAYOUT) == (False, False)
    assert mask_action(LEFT, (False, True)) == (KEEP, True)
    assert mask_action(RIGHT, (False, True)) == (RIGHT, False)
    assert mask_action(KEEP, (False, False)) == (KEEP, False)


def test_gap_safety():
    state = snapshot([(50.0, 10.0, 1), (53.0, 10.0, 2)])
    assert not gap_is_safe(state, 0, 2, 15.0, 2.0, 4.0)  # overlapping
    fast_follower = snapshot([(50.0, 5.0, 1), (40.0, 15.0, 2)])
    assert not gap_is_safe(fast_follower, 0, 2, 15.0, 2.0, 4.0)  # follower would brake hard
    assert gap_is_safe(snapshot([(50.0, 10.0, 1), (100.0, 10.0, 2), (0.0, 10.0, 2)]), 0, 2, 15.0, 2.0, 4.0)


def test_speed_term():
    state = snapshot([(0.0, 10.0, 1)])
    terms = reward_components(state, KEEP, state, LAYOUT, WEIGHTS)
    assert terms["speed"] == pytest.approx(-0.1 * abs(10.0 - LAYOUT.speed_limit))


def test_lane_change_term():
    free = snapshot([(0.0, 14.0, 1)])  # faster than the no-congestion speed
    assert reward_components(free, LEFT, free, LAYOUT, WEIGHTS)["lane_change"] == -1.0
    assert reward_components(free, KEEP, free, LAYOUT, WEIGHTS)["lane_change"] == 0.0
    held_up = snapshot([(0.0, 6.0, 1), (30.0, 3.0, 1)])  # slow and faster than the leader: justified
    assert reward_components(held_up, RIGHT, held_up, LAYOUT, WEIGHTS)["lane_change"] == 0.0
    slow_leader_faster = snapshot([(0.0, 6.0, 1), (30.0, 8.0, 1)])  # leader faster: unnecessary
    assert reward_components(slow_leader_faster, RIGHT, slow_leader_faster, LAYOUT, WEIGHTS)["lane_change"] == -1.0


def test_safety_term_counts_close_key_vehicles():
    state = snapshot([(50.0, 10.0, 1), (60.0, 4.0, 1), (45.0, 14.0, 2), (0.0, 10.0, 2)])
    # leader: gap 5 m, closing 6 m/s -> 0.83 s; right follower: gap 0 -> 0 s; far follower: same speed, ignored.
    terms = reward_components(state, KEEP, state, LAYOUT, WEIGHTS)
    assert terms["safety"] == pytest.approx(-0.5 * 2)
    crashed = reward_components(state, KEEP, state, LAYOUT, WEIGHTS, crashed=True)
    assert crashed["safety"] == pytest.approx(-0.5 * 2 - WEIGHTS.crash_penalty)


def test_missed_lane_change_term():
    # Ego slower than every lane (its own lane's speed includes a missing follower at the speed limit).
    slow = snapshot([(50.0, 3.0, 1), (60.0, 3.0, 1)])
    assert reward_components(slow, KEEP, slow, LAYOUT, WEIGHTS)["missed_lane_change"] == -1.0
    assert reward_components(slow, LEFT, slow, LAYOUT, WEIGHTS)["missed_lane_change"] == 0.0
    in_zone = snapshot([(LAYOUT.solid_zone_start + 5, 3.0, 1), (LAYOUT.solid_zone_start + 15, 3.0, 1)])
    assert reward_components(in_zone, KEEP, in_zone, LAYOUT, WEIGHTS)["missed_lane_change"] == 0.0


def test_paper_baseline():
    fast = snapshot([(0.0, 10.0, 1)])
    np.testing.assert_allclose(paper_baseline(fast, LAYOUT, congestion_speed=7.0), [0, 1, 0])
    slow_middle = snapshot([(0.0, 5.0, 1)])
    np.testing.assert_allclose(paper_baseline(slow_middle, LAYOUT, congestion_speed=7.0), [0.5, 0, 0.5])
    slow_left_edge = snapshot([(0.0, 5.0, 0)])
    np.testing.assert_allclose(paper_baseline(slow_left_edge, LAYOUT, congestion_speed=7.0), [0, 0, 1])
    slow_in_zone = snapshot([(LAYOUT.solid_zone_start, 5.0, 1)])
    np.testing.assert_allclose(paper_baseline(slow_in_zone, LAYOUT, congestion_speed=7.0), [0, 1, 0])


def test_mobil_baseline():
    # Ego lane blocked by a slow leader, right lane empty (speed limit): go right.
    state = snapshot([(0.0, 5.0, 1), (20.0, 2.0, 1), (30.0, 5.0, 0), (-20.0, 5.0, 0)])
    np.testing.assert_allclose(mobil_baseline(state, LAYOUT, gain_threshold=1.0), [0, 0, 1])
    np.testing.assert_allclose(mobil_baseline(state, LAYOUT, gain_threshold=50.0), [0, 1, 0])
