import numpy as np
import pytest

from sb3_adherence.envs.lane_change.config import LaneChangeConfig
from sb3_adherence.envs.lane_change.kinematics import IDM_PARAMETERS, MAX_BRAKING, idm_acceleration
from sb3_adherence.envs.lane_change.logic import ENTRANCE_LANE, RIGHT_TURN, STRAIGHT
from sb3_adherence.envs.lane_change.traffic import EXIT_DISTANCE, TrafficModel

# No traffic but what a test places; the first entrance vehicle is due after > 500 s.
EMPTY = LaneChangeConfig(
    fixed_vehicles=(), random_vehicles_count=0, initial_entrance_positions=(), entrance_headway_s=1000.0
)
LAYOUT = EMPTY.layout()
DT = 1.0 / EMPTY.simulation_frequency


def model(*vehicles, config=EMPTY):
    """An ego at x = 0 in lane 0 (unless moved) and ``vehicles`` as (x, lane, destination, speed, cruise)."""
    traffic = TrafficModel(config, np.random.default_rng(0))
    traffic.populate()
    for vehicle in vehicles:
        assert traffic.spawn(*vehicle)
    return traffic


def park_ego(traffic, x=-90.0, lane=3):
    traffic.x[0], traffic.y[0], traffic.speed[0] = x, lane * LAYOUT.lane_width, 0.0
    traffic.target_lane[0] = lane
    traffic.cruise_speed[0] = 0.0


def test_populate_places_the_default_scene():
    traffic = TrafficModel(LaneChangeConfig(), np.random.default_rng(0))
    traffic.populate()
    snapshot = traffic.snapshot()
    assert snapshot.ego_position == 0.0 and snapshot.ego_lane == 0 and not snapshot.ego_changing_lane
    n_fixed, n_entrance = len(EMPTY.__class__().fixed_vehicles), 7
    assert n_fixed + n_entrance < len(snapshot.positions) <= n_fixed + n_entrance + 6 + 1
    assert np.count_nonzero(snapshot.lanes == ENTRANCE_LANE) == n_entrance
    # Random vehicles keep their spacing to the others in their lane (the ego included).
    for lane in range(LAYOUT.n_lanes):
        positions = np.sort(snapshot.positions[snapshot.lanes == lane])
        assert np.all(np.diff(positions) > 0.0)


def test_idm_on_a_free_road_and_behind_a_stopped_vehicle():
    traffic = model(
        (100.0, 1, STRAIGHT, 10.0, 14.0), (112.0, 1, STRAIGHT, 0.0, 14.0), (50.0, 2, RIGHT_TURN, 10.0, 14.0)
    )
    park_ego(traffic)
    traffic.step(1)
    gap = 112.0 - 100.0 - 5.0
    braking = max(idm_acceleration(10.0, 14.0, gap, 0.0, *IDM_PARAMETERS), MAX_BRAKING)
    free = idm_acceleration(10.0, 14.0, np.inf, 0.0, *IDM_PARAMETERS)
    assert traffic.speed[1] == pytest.approx(10.0 + braking * DT, abs=1e-12)
    assert traffic.speed[3] == pytest.approx(10.0 + free * DT, abs=1e-12)
    assert braking < 0.0 < free


def test_mandatory_lane_change_toward_the_destination_lanes():
    traffic = model((100.0, 0, RIGHT_TURN, 10.0, 14.0), (100.0, 2, STRAIGHT, 10.0, 14.0))
    park_ego(traffic)
    traffic.decide(0.0)
    assert traffic.target_lane[1] == 1  # a right-turner one lane toward the right-turn lanes
    assert traffic.target_lane[2] == 1  # a straight-goer out of them
    traffic.step(EMPTY.frames_per_decision * 4)
    assert traffic.lanes()[1] == 1


def test_mandatory_change_waits_for_a_gap():
    traffic = model((100.0, 0, RIGHT_TURN, 10.0, 14.0), (101.0, 1, STRAIGHT, 10.0, 14.0))
    park_ego(traffic)
    traffic.decide(0.0)
    assert traffic.target_lane[1] == 0


def test_entrance_vehicles_merge_in_the_merge_zone_only():
    traffic = model((-50.0, ENTRANCE_LANE, STRAIGHT, 5.0, 14.0), (50.0, ENTRANCE_LANE, STRAIGHT, 5.0, 14.0))
    park_ego(traffic)
    traffic.decide(0.0)
    assert traffic.target_lane[1] == ENTRANCE_LANE and traffic.target_lane[2] == 0


def test_discretionary_change_for_an_acceleration_gain_only():
    # Lane 1 is straight; lane 0 (straight too) is free: overtake the slow leader there.
    traffic = model((100.0, 1, STRAIGHT, 10.0, 14.0), (110.0, 1, STRAIGHT, 2.0, 14.0), (60.0, 1, STRAIGHT, 10.0, 14.0))
    park_ego(traffic)
    traffic.decide(0.0)
    assert traffic.target_lane[1] == 0  # held up: changes
    assert traffic.target_lane[3] == 1  # 50 m behind, barely held up: stays
    # Never out of the destination lanes: a right-turner in lane 2 held up does not go to lane 1.
    traffic = model((100.0, 2, RIGHT_TURN, 10.0, 14.0), (110.0, 2, RIGHT_TURN, 0.0, 14.0))
    park_ego(traffic)
    traffic.decide(0.0)
    assert traffic.target_lane[1] == 3


def test_a_driver_stuck_at_the_solid_zone_gives_up_its_route():
    zone = LAYOUT.solid_zone_start
    # A right-turner stopped in lane 1 just before the zone, lane 2 blocked beside it.
    traffic = model((zone - 5.0, 1, RIGHT_TURN, 0.0, 14.0), (zone - 5.0, 2, RIGHT_TURN, 0.0, 0.0))
    park_ego(traffic)
    period, give_up = EMPTY.decision_period, EMPTY.traffic_give_up_time_s
    for step in range(int(give_up / period)):
        traffic.decide(step * period)
        assert traffic.destination[1] == RIGHT_TURN and traffic.target_lane[1] == 1
    traffic.decide(give_up)
    assert traffic.destination[1] == STRAIGHT  # now in one of its destination lanes: waits no more


def test_spawning_and_removal():
    traffic = model((EMPTY.road_length + EXIT_DISTANCE + 1.0, 1, STRAIGHT, 10.0, 14.0))
    traffic.decide(0.0)
    assert not traffic.active[1]
    # The entrance injects a vehicle when one is due and its start is clear.
    traffic.next_entrance_time = 0.0
    traffic.decide(0.0)
    start = -EMPTY.entrance_upstream_length
    entering = traffic.active & (traffic.x == start)
    assert np.count_nonzero(entering) == 1 and traffic.lanes()[entering][0] == ENTRANCE_LANE
    assert traffic.next_entrance_time > 0.0
    traffic.next_entrance_time = 0.0
    traffic.decide(0.0)  # blocked by the vehicle just injected
    assert np.count_nonzero(traffic.active & (traffic.x == start)) == 1
    full = model(config=LaneChangeConfig.from_dict({"max_vehicles": 1}, base=EMPTY))
    assert full.spawn(10.0, 1, STRAIGHT, 1.0, 1.0) and not full.spawn(20.0, 1, STRAIGHT, 1.0, 1.0)


def test_only_collisions_of_the_ego_count():
    traffic = model((50.0, 2, STRAIGHT, 0.0, 0.0), (52.0, 2, STRAIGHT, 0.0, 0.0), (3.0, 0, STRAIGHT, 0.0, 0.0))
    traffic.speed[0] = 0.0
    traffic.step(1)
    assert traffic.crashed.tolist()[:4] == [True, False, False, True]
    assert traffic.ego_crashed
    speed = traffic.speed[:4].copy()
    traffic.step(1)
    assert traffic.speed[0] == 0.0 and speed[0] == 0.0  # a crashed vehicle stops


def test_snapshot_is_a_copy_with_the_ego_first():
    traffic = model((50.0, 2, STRAIGHT, 3.0, 5.0))
    snapshot = traffic.snapshot()
    snapshot.positions[:] = -1.0
    assert traffic.x[0] == 0.0 and traffic.x[1] == 50.0
    assert traffic.snapshot().lanes.tolist() == [0, 2]
    traffic.steer_ego(1)
    assert traffic.snapshot().ego_changing_lane
