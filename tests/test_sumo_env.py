"""LaneChangeSumo-v0 (the extra ``sumo``): checkers, seeding, the contract, every compliance model, a short training."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gymnasium_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import sb3_adherence  # noqa: F401  (registers the envs)
from sb3_adherence.contract import parse_step_infos
from sb3_adherence.envs.lane_change.config_checks import COMPLIANCE_NAMES
from sb3_adherence.envs.lane_change.logic import KEEP, OBSERVATION_SIZE
from sb3_adherence.envs.sumo import town06

ENV_ID = "LaneChangeSumo-v0"


def episode(env: gym.Env, seed: int, actions: int = 0, max_steps: int = 200) -> tuple[list, dict]:
    """(observations, rewards, infos) of one episode with random recommendations from ``actions``' generator."""
    rng = np.random.default_rng(actions)
    observation, info = env.reset(seed=seed)
    trace = [observation, info]
    for _ in range(max_steps):
        observation, reward, terminated, truncated, info = env.step(int(rng.integers(3)))
        trace += [observation, reward, terminated, truncated, info]
        if terminated or truncated:
            break
    return trace, info


def same(a: object, b: object) -> bool:
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    if isinstance(a, np.ndarray) or isinstance(a, float):
        return np.array_equal(a, b, equal_nan=True)
    return a == b


@pytest.fixture
def env():
    environment = gym.make(ENV_ID)
    yield environment
    environment.close()


def test_env_checkers(env):
    gymnasium_check_env(env.unwrapped, skip_render_check=True)
    sb3_check_env(env.unwrapped, warn=True)
    assert env.observation_space.shape == (OBSERVATION_SIZE,)


def test_same_seed_same_episode_also_after_other_episodes_and_in_a_new_env(env):
    first, end = episode(env, 5)
    episode(env, 3)
    again, _ = episode(env, 5)
    fresh_env = gym.make(ENV_ID)
    fresh, _ = episode(fresh_env, 5)
    fresh_env.close()
    assert len(first) > 10 and "travel_time" in end
    assert all(same(a, b) for a, b in zip(first, again, strict=True))
    assert all(same(a, b) for a, b in zip(first, fresh, strict=True))
    other, _ = episode(env, 6)
    assert not all(same(a, b) for a, b in zip(first, other, strict=False))


def test_contract_at_every_step():
    env = gym.make(ENV_ID, theta=0.5)
    observation, info = env.reset(seed=11)
    baseline = info["baseline_action"]
    assert info["baseline_probs"][baseline] == 1.0  # SUMO's wish as a one-hot
    rng = np.random.default_rng(0)
    for _ in range(60):
        recommended = int(rng.integers(3))
        observation, reward, terminated, truncated, info = env.step(recommended)
        steps = parse_step_infos([info], 3)
        assert steps.recommended_actions[0] == recommended and steps.baseline_actions[0] == baseline
        assert info["executed_action"] in (recommended, baseline)
        assert info["applied_action"] == info["executed_action"] or info["action_masked"] or info["safety_refused"]
        assert np.isclose(sum(info["reward_components"].values()), reward)
        baseline = info["next_baseline_action"]
        if terminated or truncated:
            break
    assert {"travel_time", "average_speed_kmh", "lane_changes", "missed_route"} <= info.keys()
    env.close()


@pytest.mark.parametrize("theta, follows", [(1.0, True), (0.0, False)])
def test_theta_one_follows_theta_zero_drives_itself(theta, follows):
    env = gym.make(ENV_ID, theta=theta)
    env.reset(seed=2)
    for _ in range(15):
        *_, terminated, truncated, info = env.step(KEEP)
        assert info["executed_action"] == (KEEP if follows else info["baseline_action"])
        if terminated or truncated:
            break
    env.close()


@pytest.mark.parametrize("compliance", COMPLIANCE_NAMES)
def test_every_compliance_model(compliance):
    env = gym.make(ENV_ID, theta=0.6, config={"compliance": compliance, "compliance_drift_episodes": 2})
    thetas = []
    for seed in (1, 2):
        env.reset(seed=seed)
        for _ in range(8):
            *_, terminated, truncated, info = env.step(0)
            thetas.append(info["compliance_probability"])
            if terminated or truncated:
                break
    assert all(0.0 <= theta <= 1.0 for theta in thetas)
    if compliance == "constant":
        assert set(thetas) == {0.6}
    else:  # each of the others moves theta away from 0.6 somewhere (a slower lane, a second episode, trust)
        assert set(thetas) != {0.6}
    env.close()


def test_the_drivers_own_changes_come_from_sumo():
    env = gym.make(ENV_ID, theta=0.0)
    changes = []
    for seed in range(4):
        *_, end = episode(env, seed)
        changes.append(end["lane_changes"])
    assert sum(changes) >= 1  # SUMO's lane-change model changes lanes on its own
    env.close()


@pytest.mark.parametrize(
    "config, key",
    [({"road_length": 200.0}, "road_length"), ({"max_vehicles": 30}, "max_vehicles"), ({"colour": 1}, "colour"),
     ({"gui": True}, "gui"), ({"lane_change_model": "LC2025"}, "lane_change_model"), ({"theta": 2.0}, "theta"),
     ({"baseline": "carla"}, "baseline")],
)  # fmt: skip
def test_bad_config_names_the_key(config, key):
    with pytest.raises(ValueError, match=key):
        gym.make(ENV_ID, config=config)


def test_envs_of_one_process_take_turns_in_libsumo():
    training, evaluation = gym.make(ENV_ID), gym.make(ENV_ID)
    training.reset(seed=1)
    for _ in range(3):
        training.step(KEEP)
    position = training.unwrapped.snapshot().ego_position
    episode(evaluation, 9, max_steps=5)
    *_, info = training.step(KEEP)  # resumes its own state, 1 s further on
    assert 0.0 < info["position"] - position < 20.0
    training.close()
    evaluation.close()


def test_traci_backend_gives_libsumos_episode(env):
    libsumo_trace, _ = episode(env, 4, max_steps=6)
    traci_env = gym.make(ENV_ID, config={"backend": "traci"})
    traci_trace, _ = episode(traci_env, 4, max_steps=6)
    traci_env.close()
    assert all(same(a, b) for a, b in zip(libsumo_trace, traci_trace, strict=True))


def test_rgb_frame_from_sumo_positions():
    env = gym.make(ENV_ID, render_mode="rgb_array")
    env.reset(seed=0)
    env.step(KEEP)
    frame = env.render()
    assert frame.shape == (200, 900, 3) and frame.std() > 0
    env.close()


def test_town06_places_map_to_stretch_positions():
    for position in (-50.0, 0.0, 40.0, 150.0, 250.0, 290.0):
        edge, lane_position = town06.departure_place(position)
        assert edge in {town06.UPSTREAM_EDGE} | {name for name, _, _ in town06.STRAIGHT_EDGES}
        if edge != town06.UPSTREAM_EDGE:
            start = dict((name, x) for name, x, _ in town06.STRAIGHT_EDGES)[edge]
            back = town06.stretch_position(edge, lane_position, start + lane_position)
            assert abs(back - position) < 45.0  # a junction moves a vehicle to the nearer edge's end
    assert town06.stretch_position("-39", 10.0, 350.0) is None  # past the stop line
    assert town06.stretch_lane("-18", 4) == -1 and town06.stretch_lane("-19", 0) == 3


def test_short_adherence_dqn_training():
    from sb3_adherence import AdherenceDQN

    env = gym.make(ENV_ID)
    model = AdherenceDQN("MlpPolicy", env, learning_starts=50, buffer_size=1000, seed=0, device="cpu")
    model.learn(300)
    assert model.num_timesteps == 300 and 0.0 <= model.theta_hat <= 1.0
    env.close()


def test_with_dawdling_a_seed_still_gives_one_episode():
    env = gym.make(ENV_ID, config={"dawdling": 0.5})  # each reset reloads SUMO with a seed from the env's generator
    first, _ = episode(env, 5, max_steps=15)
    episode(env, 3, max_steps=5)
    again, _ = episode(env, 5, max_steps=15)
    env.close()
    assert all(same(a, b) for a, b in zip(first, again, strict=True))


# ----------------------------------------------------------------- LaneChangeSumoSituations-v0
SITUATIONS_ID = "LaneChangeSumoSituations-v0"


def test_situations_env_checkers_and_observation_layout():
    from sb3_adherence.envs.lane_change.env import observation_space
    from sb3_adherence.envs.lane_change.logic import observation_fields

    env = gym.make(SITUATIONS_ID)
    gymnasium_check_env(env.unwrapped, skip_render_check=True)
    sb3_check_env(env.unwrapped, warn=True)
    lane_change = gym.make("LaneChangeSituations-v0")
    assert env.observation_space == observation_space(lane_change.unwrapped.config) == lane_change.observation_space
    assert env.observation_space.shape == (len(observation_fields(True)),)
    env.close()


def test_situations_same_seed_same_episode():
    env = gym.make(SITUATIONS_ID, theta=0.5)
    first, _ = episode(env, 7)
    episode(env, 8)
    again, _ = episode(env, 7)
    env.close()
    fresh_env = gym.make(SITUATIONS_ID, theta=0.5)
    fresh, _ = episode(fresh_env, 7)
    fresh_env.close()
    assert all(same(a, b) for a, b in zip(first, again, strict=True))
    assert all(same(a, b) for a, b in zip(first, fresh, strict=True))


def sumo_route_end(env: gym.Env, vehicle: str) -> str:
    return env.unwrapped._simulation.api.vehicle.getRoute(vehicle)[-1]


@pytest.mark.parametrize("probability, last_edge", [(1.0, town06.RIGHT_EDGE), (0.0, town06.STRAIGHT_EDGE)])
def test_ego_destination_is_its_sumo_route_and_missing_it_costs_the_detour(probability, last_edge):
    config = {"ego_right_turn_probability": probability, "ego_start_lanes": (0,), "missed_route_penalty": 50.0}
    env = gym.make(SITUATIONS_ID, theta=1.0, config=config)
    observation, _ = env.reset(seed=1)
    assert sumo_route_end(env, "ego") == last_edge and observation[OBSERVATION_SIZE] == probability
    terminated = truncated = False
    while not (terminated or truncated):  # always "keep": the ego stays in the leftmost lane, a straight lane
        _, reward, terminated, truncated, info = env.step(KEEP)
    env.close()
    assert info["missed_route"] == (probability == 1.0) and info["reached_stop_line"]
    assert info["reward_components"]["route"] == (-50.0 if probability == 1.0 else 0.0)
    assert np.isclose(sum(info["reward_components"].values()), reward)


def test_ego_start_lane_is_drawn_from_ego_start_lanes():
    env = gym.make(SITUATIONS_ID, config={"ego_start_lanes": (2,)})
    env.reset(seed=0)
    assert env.unwrapped.snapshot().ego_lane == 2
    assert env.unwrapped._simulation.api.vehicle.getLaneIndex("ego") == town06.sumo_lane(2)
    env.close()


def test_a_blocked_lane_has_a_vehicle_stopped_in_the_zone_for_the_whole_episode():
    from sb3_adherence.envs.sumo.env import BLOCKED_ID

    env = gym.make(SITUATIONS_ID, config={"blocked_lane_probability": 1.0, "blocked_zone": (120.0, 190.0)})
    other = gym.make(ENV_ID)
    observation, _ = env.reset(seed=4)
    snapshot = env.unwrapped.snapshot()
    lane, position = snapshot.blocked_lane, snapshot.blocked_position
    assert lane is not None and 120.0 <= position <= 190.0
    assert observation[OBSERVATION_SIZE + 1] == lane / 3 and observation[OBSERVATION_SIZE + 2] > 0
    for step in range(12):
        env.step(KEEP)
        vehicles = env.unwrapped._simulation.api.vehicle
        assert vehicles.getSpeed(BLOCKED_ID) == 0.0 and vehicles.getLaneIndex(BLOCKED_ID) == town06.sumo_lane(lane)
        assert abs(vehicles.getPosition(BLOCKED_ID)[0] - town06.X_START - position) < 0.5
        if step == 5:
            episode(other, 2, max_steps=3)  # another env's turn in libsumo: the stop is in the saved state
    env.close()
    other.close()


def test_a_flooded_entrance_sends_its_vehicles_straight_on():
    config = {"entrance_right_turn_probability": 1.0, "entrance_flood_right_turn_probability": 0.0}
    ends = {}
    for flood in (0.0, 1.0):
        env = gym.make(SITUATIONS_ID, config={**config, "entrance_flood_probability": flood})
        observation, _ = env.reset(seed=0)
        api = env.unwrapped._simulation.api
        entrance = [v for v in (*api.vehicle.getIDList(), *api.simulation.getPendingVehicles()) if "entrance" in v]
        ends[flood] = {sumo_route_end(env, vehicle) for vehicle in entrance}
        assert observation[-1] == flood
        env.close()
    assert ends == {0.0: {town06.RIGHT_EDGE}, 1.0: {town06.STRAIGHT_EDGE}}


@pytest.mark.parametrize(
    "config, key",
    [({"blocked_zone": (80.0, 110.0)}, "blocked_zone"), ({"max_vehicles": 25}, "max_vehicles"),
     ({"ego_start_lanes": (4,)}, "ego_start_lanes")],
)  # fmt: skip
def test_situation_keys_town06_cannot_honour_are_refused(config, key):
    with pytest.raises(ValueError, match=key):
        gym.make(SITUATIONS_ID, config=config)


def test_situation_observation_is_fixed_when_the_env_is_made():
    env = gym.make(ENV_ID, config={"blocked_lane_probability": 1.0})
    observation, _ = env.reset(seed=0)
    assert observation.shape == (OBSERVATION_SIZE,)  # LaneChangeSumo-v0 does not observe the situation
    with pytest.raises(ValueError, match="situation_observation"):
        env.reset(seed=0, options={"config": {"situation_observation": True}})
    observation, _ = env.reset(seed=0)  # the refused config left the env as it was
    assert observation.shape == (OBSERVATION_SIZE,) and not env.unwrapped.config.situation_observation
    env.close()
