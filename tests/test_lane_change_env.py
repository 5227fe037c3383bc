import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

from sb3_adherence import ComplianceEstimator
from sb3_adherence.contract import parse_step_infos
from sb3_adherence.envs.lane_change import LaneChangeEnv
from sb3_adherence.envs.lane_change.logic import KEEP

END_KEYS = ("travel_time", "average_speed_kmh", "lane_changes", "crashed", "episode_reward_components")
COMPONENTS = {"speed", "lane_change", "safety", "missed_lane_change"}


def run(env, seed, actions):
    obs, _ = env.reset(seed=seed)
    trajectory = [obs]
    for action in actions:
        obs, reward, terminated, truncated, info = env.step(action)
        trajectory.append((obs, reward, terminated, truncated, info))
        if terminated or truncated:
            break
    return trajectory


def test_env_checkers():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        gym_check_env(LaneChangeEnv(), skip_render_check=True)
        sb3_check_env(LaneChangeEnv())


def test_same_seed_same_trajectory_and_different_seed_different_traffic():
    actions = np.random.default_rng(0).integers(0, 3, size=40)
    first, second = run(LaneChangeEnv(), 3, actions), run(LaneChangeEnv(), 3, actions)
    assert len(first) == len(second)
    np.testing.assert_array_equal(first[0], second[0])
    for a, b in zip(first[1:], second[1:], strict=True):
        np.testing.assert_array_equal(a[0], b[0])
        assert a[1:4] == b[1:4]
        assert a[4].keys() == b[4].keys()
        for key in a[4]:
            np.testing.assert_equal(a[4][key], b[4][key])
    env = LaneChangeEnv()
    env.reset(seed=3)
    positions_3 = env.snapshot().positions
    env.reset(seed=4)
    assert positions_3.shape != env.snapshot().positions.shape or not np.allclose(positions_3, env.snapshot().positions)


def test_info_contract_and_episode_end_keys():
    env = LaneChangeEnv(theta=0.5)
    trajectory = run(env, 0, np.random.default_rng(1).integers(0, 3, size=200))
    for _, reward, _terminated, _truncated, info in trajectory[1:]:
        parse_step_infos([info], 3)
        assert set(info["reward_components"]) == COMPONENTS
        assert reward == pytest.approx(sum(info["reward_components"].values()))
        assert abs(reward) < 20.0
        if info["action_masked"] or info["safety_refused"]:
            assert info["applied_action"] == KEEP
        else:
            assert info["applied_action"] == info["executed_action"]
    *_, terminated, truncated, info = trajectory[-1]
    assert terminated or truncated
    for key in END_KEYS:
        assert key in info
    assert 0.0 < info["average_speed_kmh"] < 60.0


def test_masking_in_env_at_left_edge():
    env = LaneChangeEnv(theta=1.0)
    env.reset(seed=0)
    assert env.snapshot().ego_lane == 0  # the ego starts in the leftmost freeway lane
    _, _, _, _, info = env.step(0)
    assert info["recommended_action"] == info["executed_action"] == 0
    assert info["action_masked"] and info["applied_action"] == KEEP


def test_compliance_rate_within_binomial_error():
    theta = 0.5
    env = LaneChangeEnv(theta=theta, config={"time_limit_s": 60.0, "safety_check": False})
    complied = counted = 0
    rng = np.random.default_rng(0)
    for seed in range(40):
        env.reset(seed=seed)
        done = False
        while not done:
            _, _, terminated, truncated, info = env.step(int(rng.integers(0, 3)))
            done = terminated or truncated
            # Only where the two differ does the executed action reveal compliance.
            if info["recommended_action"] == info["baseline_action"]:
                continue
            counted += 1
            complied += info["executed_action"] == info["recommended_action"]
    assert counted > 100
    rate = complied / counted
    assert abs(rate - theta) < 4 * np.sqrt(theta * (1 - theta) / counted)


@pytest.mark.parametrize(
    ("config", "message"),
    [
        ({"no_such_key": 1}, "Unknown LaneChangeEnv config keys"),
        ({"theta": 1.5}, "probability"),
        ({"road_length": -1.0}, "positive"),
        ({"lanes_count": 2, "right_turn_lanes": 2}, "right_turn_lanes"),
        ({"baseline": "nobody"}, "baseline"),
        ({"simulation_frequency": 7, "policy_frequency": 2}, "multiple"),
        ({"fixed_vehicles": [[10.0, 9, 0]]}, "fixed_vehicles"),
        ({"random_vehicles_count": 2.5}, "random_vehicles_count"),
        ({"max_vehicles": 5}, "max_vehicles"),
        ({"initial_entrance_positions": [500.0]}, "initial_entrance_positions"),
    ],
)
def test_config_validation(config, message):
    with pytest.raises(ValueError, match=message):
        LaneChangeEnv(config=config)


def test_mobil_and_callable_baselines():
    env = LaneChangeEnv(baseline="mobil", theta=0.0)
    run(env, 0, [1] * 5)
    env = LaneChangeEnv(baseline=lambda snapshot, layout: np.array([0.0, 1.0, 0.0]), theta=0.0)
    for _, _, _, _, info in run(env, 0, [2] * 5)[1:]:
        assert info["executed_action"] == info["applied_action"] == KEEP


def test_theta_estimate_from_the_env_is_unbiased_where_masking_would_bias_it():
    """The human's action, not the road's override, is the executed one: the estimate has binomial error only."""
    theta = 0.3
    env = gym.make("LaneChange-v0", theta=theta)
    informative = ComplianceEstimator()
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    for _ in range(4000):
        _, _, terminated, truncated, info = env.step(int(rng.integers(3)))
        steps = parse_step_infos([info], 3)
        informative.update(*steps[:3])
        if terminated or truncated:
            env.reset()
    standard_error = np.sqrt(theta * (1 - theta) / informative.n_informative)
    assert informative.n_informative > 500
    assert abs(informative.theta_hat - theta) < 4 * standard_error


def test_import_is_light_and_registration_is_by_entry_point():
    import subprocess
    import sys

    code = (
        "import sys, gymnasium as gym, sb3_adherence;"
        "assert 'highway_env' not in sys.modules and 'rl_zoo3' not in sys.modules, 'heavy import';"
        "env = gym.make('LaneChange-v0', render_mode='rgb_array'); env.reset(seed=0); env.step(1); env.render();"
        "assert 'highway_env' not in sys.modules, 'highway-env is for the fidelity tests only';"
        "print(env.unwrapped.__class__.__name__)"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert result.stdout.strip() == "LaneChangeEnv"


def test_bad_recommendations_are_refused_not_truncated():
    env = LaneChangeEnv()
    env.reset(seed=0)
    for bad in (2.9, 3, -1):
        with pytest.raises(ValueError, match="recommended lane change"):
            env.step(bad)


def test_travel_time_only_for_drives_that_reach_the_stop_line():
    env = LaneChangeEnv(config={"time_limit_s": 5.0})  # too short to reach the stop line
    *_, info = run(env, 0, [1] * 10)[-1]
    assert not info["reached_stop_line"] and np.isnan(info["travel_time"]) and info["average_speed_kmh"] > 0


def test_api_is_gymnasiums_and_the_frame_state_is_the_current_one():
    """No inherited highway-env API that could raise or read stale state: a plain gym.Env over the traffic model."""
    from highway_env.envs.common.abstract import AbstractEnv

    env = LaneChangeEnv(theta=1.0)
    assert isinstance(env, gym.Env) and not isinstance(env, AbstractEnv)
    assert not hasattr(env, "vehicle") and not hasattr(env, "get_available_actions")
    env.reset(seed=0)
    frame = env.frame_state()
    assert frame.recommended_action is None and frame.theta is None and frame.time == 0.0
    for _ in range(3):
        _, _, _, _, info = env.step(2)
    frame = env.frame_state()
    np.testing.assert_array_equal(frame.x, env.snapshot().positions)
    assert frame.x[frame.ego_index] == info["position"] > 20.0  # moved: not the start position
    assert frame.time == info["time"] == 3.0 and frame.theta == 1.0
    assert (frame.recommended_action, frame.executed_action, frame.applied_action) == (
        2,
        info["executed_action"],
        info["applied_action"],
    )
    assert frame.lateral[frame.ego_index] == pytest.approx(frame.ego_lane * env.config.lane_width, abs=2.0)


def test_run_driver_alone_is_the_driver_ignoring_every_recommendation():
    from sb3_adherence.evaluation import run_driver_alone, run_episodes

    seeds = range(2)
    alone = run_driver_alone({"config": {"time_limit_s": 30.0}}, seeds, final_keys=("lane_changes", "missed_route"))
    # theta = 0: whatever is recommended, the human drives on its own; the same seeded draws.
    env = gym.make("LaneChange-v0", theta=0.0, config={"time_limit_s": 30.0})
    pushed = run_episodes(lambda observation: 2, env, seeds, final_keys=("lane_changes", "missed_route"))
    assert alone == pushed
    assert set(alone[0]) >= {"return", "truncated", "lane_changes", "missed_route", "speed", "safety"}
    counted = run_episodes(lambda observation: 1, env, seeds, step_metrics={"one": lambda env: 1.0})
    assert [episode["one"] for episode in counted] == [1.0, 1.0]


def test_scenario_check_runs_and_writes_only_when_asked(tmp_path):
    import os
    import subprocess
    import sys

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    results = os.path.join(root, "benchmarks", "results")
    before = {name: os.path.getmtime(os.path.join(results, name)) for name in os.listdir(results)}
    command = [sys.executable, "-m", "benchmarks.scenario_check", "--episodes", "2", "--seed-start", "5"]
    result = subprocess.run(command, capture_output=True, text=True, check=True, cwd=root)
    assert "| baseline only (theta=0) |" in result.stdout
    assert before == {name: os.path.getmtime(os.path.join(results, name)) for name in os.listdir(results)}
    subprocess.run([*command, "--output", str(tmp_path / "check.md")], capture_output=True, check=True, cwd=root)
    assert "travel-time gain" in (tmp_path / "check.md").read_text()
