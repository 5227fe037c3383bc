"""The compiled vehicle models against highway-env's own classes, on random states.

Where the models differ on purpose (see the docstring of ``sb3_adherence.envs.lane_change.kinematics``), the
states are drawn where the difference does not apply, and the difference itself is checked.
``ControlledVehicle.speed_control`` has no counterpart: like highway-env's IDMVehicle, the traffic uses IDM
instead of the proportional speed controller.
"""

import numpy as np
import pytest
from highway_env.road.lane import StraightLane
from highway_env.road.road import Road, RoadNetwork
from highway_env.vehicle.behavior import IDMVehicle
from highway_env.vehicle.controller import ControlledVehicle
from highway_env.vehicle.kinematics import Vehicle

from sb3_adherence.envs.lane_change.kinematics import (
    MIN_STEERING_SPEED,
    VEHICLE_LENGTH,
    bicycle_step,
    idm_acceleration,
    steering_angle,
)

LANE_WIDTH = 3.5
N_STATES = 300


def straight_road(n_lanes=3):
    network = RoadNetwork()
    for lane in range(n_lanes):
        y = lane * LANE_WIDTH
        network.add_lane("a", "b", StraightLane([-1000.0, y], [1000.0, y], width=LANE_WIDTH))
    return Road(network=network, np_random=np.random.default_rng(0))


def test_vehicle_dimensions_are_highway_envs():
    assert VEHICLE_LENGTH == Vehicle.LENGTH


def test_idm_matches_idm_vehicle_with_its_parameters_and_centre_distance():
    road, rng = straight_road(1), np.random.default_rng(0)
    # highway-env's parameters; its d is measured centre to centre, our gap is given the same number.
    parameters = (
        IDMVehicle.COMFORT_ACC_MAX,
        -IDMVehicle.COMFORT_ACC_MIN,
        IDMVehicle.DISTANCE_WANTED,
        IDMVehicle.TIME_WANTED,
    )
    compared = clipped = 0
    for _ in range(N_STATES):
        speed, leader_speed = rng.uniform(0.0, 20.0, size=2)
        target_speed, distance = rng.uniform(1.0, 20.0), rng.uniform(1.0, 100.0)
        ego = IDMVehicle(road, [0.0, 0.0], 0.0, speed, target_speed=target_speed)
        front = Vehicle(road, [distance, 0.0], 0.0, leader_speed)
        ours = idm_acceleration(speed, target_speed, distance, leader_speed, *parameters)
        np.testing.assert_allclose(
            idm_acceleration(speed, target_speed, np.inf, 0.0, *parameters),
            ego.acceleration(ego, None),
            rtol=0,
            atol=1e-9,
        )
        dynamic = speed * parameters[3] + speed * (speed - leader_speed) / (2 * np.sqrt(parameters[0] * parameters[1]))
        if dynamic >= 0.0:
            np.testing.assert_allclose(ours, ego.acceleration(ego, front), rtol=0, atol=1e-9)
            compared += 1
        else:
            # Deliberate: Treiber's desired gap never shrinks below the jam distance, highway-env's does.
            assert ours <= ego.acceleration(ego, front) + 1e-9
            clipped += 1
    assert compared > 100 and clipped > 10


def test_steering_matches_controlled_vehicle():
    road, rng = straight_road(), np.random.default_rng(1)
    compared = 0
    for _ in range(N_STATES):
        target_lane = int(rng.integers(3))
        y = rng.uniform(-0.5, 2.5) * LANE_WIDTH
        heading, speed = rng.uniform(-0.4, 0.4), rng.uniform(MIN_STEERING_SPEED, 20.0)
        vehicle = ControlledVehicle(road, [0.0, y], heading, speed)
        expected = vehicle.steering_control(("a", "b", target_lane))
        ours = steering_angle(y, target_lane * LANE_WIDTH, heading, speed)
        np.testing.assert_allclose(ours, expected, rtol=0, atol=1e-9)
        compared += abs(expected) > 1e-3
    assert compared > 100


def test_steering_below_min_speed_is_deliberately_gentler():
    road = straight_road()
    vehicle = ControlledVehicle(road, [0.0, 0.0], 0.0, 0.05)
    # highway-env steers fully toward a lane 3.5 m away at 5 cm/s; ours counts the speed as MIN_STEERING_SPEED.
    assert abs(vehicle.steering_control(("a", "b", 1))) == pytest.approx(ControlledVehicle.MAX_STEERING_ANGLE)
    assert steering_angle(0.0, LANE_WIDTH, 0.0, 0.05) == pytest.approx(steering_angle(0.0, LANE_WIDTH, 0.0, 1.0))


def test_bicycle_model_matches_vehicle_step():
    road, rng = straight_road(), np.random.default_rng(2)
    dt = 0.1
    for _ in range(N_STATES):
        x, y = rng.uniform(-100.0, 300.0), rng.uniform(0.0, 2 * LANE_WIDTH)
        heading, speed = rng.uniform(-0.4, 0.4), rng.uniform(0.5, 20.0)
        # Keep the new speed positive: ours floors it at 0 (no reversing), highway-env does not.
        acceleration = rng.uniform(-min(8.0, 0.9 * speed / dt), 3.0)
        steering = rng.uniform(-ControlledVehicle.MAX_STEERING_ANGLE, ControlledVehicle.MAX_STEERING_ANGLE)
        vehicle = Vehicle(road, [x, y], heading, speed)
        vehicle.act({"steering": steering, "acceleration": acceleration})
        vehicle.step(dt)
        ours = bicycle_step(x, y, heading, speed, acceleration, steering, dt)
        np.testing.assert_allclose(ours, [*vehicle.position, vehicle.heading, vehicle.speed], rtol=0, atol=1e-9)


def test_lane_change_trajectory_matches_controlled_vehicle_over_many_frames():
    """The controller and the bicycle model together, closed loop: a 3.5 m lane change at constant speed."""
    road = straight_road()
    vehicle = ControlledVehicle(road, [0.0, 0.0], 0.0, 12.0, target_lane_index=("a", "b", 1))
    x, y, heading, speed, dt = 0.0, 0.0, 0.0, 12.0, 0.1
    for _ in range(40):
        vehicle.act({"steering": vehicle.steering_control(("a", "b", 1)), "acceleration": 0.0})
        vehicle.step(dt)
        x, y, heading, speed = bicycle_step(
            x, y, heading, speed, 0.0, steering_angle(y, LANE_WIDTH, heading, speed), dt
        )
        np.testing.assert_allclose([x, y, heading], [*vehicle.position, vehicle.heading], rtol=0, atol=1e-9)
    assert y == pytest.approx(LANE_WIDTH, abs=0.05)
