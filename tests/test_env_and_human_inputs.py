"""Issue 20 (env and human side): bad values are refused with an error that names them and says what to do."""

import dataclasses
import math

import gymnasium as gym
import numpy as np
import pytest

import sb3_adherence  # noqa: F401  (registers LaneChange-v0)
from sb3_adherence import DriftingCompliance, HumanComplianceWrapper, SimulatedDriver, TrustCompliance, linear_drift
from sb3_adherence.envs.lane_change import LaneChangeConfig, LaneChangeEnv
from sb3_adherence.envs.lane_change.vector import make_sb3_vec_env

# Numeric checks without a bound of their own (probabilities and rates are in [0, 1] by their check).
UNBOUNDED_CHECKS = ("int", "positive", "non_negative", "finite")
SPECS = {spec.name: spec.metadata for spec in dataclasses.fields(LaneChangeConfig)}


@pytest.mark.parametrize(
    "overrides",
    [
        {"speed_limit_kmh": 1e155},  # NaN observations and rewards before
        {"simulation_frequency": 10**9},  # a step ran past 40 s
        {"speed_weight": 1e308},  # non-finite rewards
        {"road_length": 1e300},  # the position observation pinned at 0
        {"screen_width": 100_000, "screen_height": 100_000},  # pygame out of memory
        {"compliance_drift_episodes": 10**400},  # beyond any int64
        {"lane_width": 10**400},  # an int too large for a float
    ],
)
def test_numbers_beyond_the_keys_upper_bounds_are_refused_naming_the_key_and_its_bound(overrides):
    key = next(iter(overrides))
    with pytest.raises(ValueError, match=rf"'{key}' must be (at most|a finite number)"):
        LaneChangeConfig.from_dict(overrides)


def test_every_numeric_key_but_the_trust_threshold_has_an_upper_bound_with_a_unit():
    unbounded = [key for key, spec in SPECS.items() if spec["check"] in UNBOUNDED_CHECKS and not spec.get("maximum")]
    assert unbounded == ["compliance_trust_reward_threshold"]  # only compared with rewards
    physical = [key for key, spec in SPECS.items() if spec.get("maximum") is not None and spec["unit"] == ""]
    assert physical == ["crash_penalty"]  # the one dimensionless bounded key (a weight, bounded numerically)


@pytest.mark.parametrize("key", [key for key, spec in SPECS.items() if spec.get("maximum") is not None])
def test_at_its_upper_bound_each_key_gives_finite_observations_and_rewards(key):
    maximum = SPECS[key].get("maximum")
    value = int(maximum) if SPECS[key]["check"] == "int" else float(maximum)
    overrides = {key: value}
    if key == "road_length":
        overrides["time_limit_s"] = 10.0
    try:
        env = LaneChangeEnv(config=overrides)
    except ValueError as error:  # the bound is above what another key allows: its relation is checked
        assert "at most" not in str(error)
        return
    obs, _ = env.reset(seed=0)
    for step in range(3):
        assert np.all(np.isfinite(obs))
        obs, reward, terminated, truncated, _ = env.step(step % 3)
        assert math.isfinite(reward) and np.isfinite(np.float32(reward))
        if terminated or truncated:
            break


def test_trust_validates_its_own_arguments_with_the_check_the_config_uses():
    with pytest.raises(ValueError, match="reward_threshold must be a finite number, got nan"):
        TrustCompliance(reward_threshold=float("nan"))
    with pytest.raises(ValueError, match="'compliance_trust_reward_threshold' must be a finite number, got nan"):
        LaneChangeConfig(compliance_trust_reward_threshold=float("nan"))
    with pytest.raises(ValueError, match="learning_rate must be a finite number, got '0.1'"):
        TrustCompliance(learning_rate="0.1")
    with pytest.raises(ValueError, match="duration must be an integer >= 0"):
        linear_drift(0.5, 0.2, 0, 2.5)


def test_a_compliance_given_as_an_array_is_refused_not_stored():
    with pytest.raises(ValueError, match="'compliance' is array.*ndarray.*a str"):
        LaneChangeConfig(compliance=np.array(["drift"]))
    with pytest.raises(ValueError, match="'baseline' is array"):
        LaneChangeConfig(baseline=np.array(["mobil"]))


def test_drift_errors_say_what_the_model_is():
    model = DriftingCompliance(linear_drift(0.8, 0.2, begin=0, duration=10), unit="episode")
    assert "object at 0x" not in repr(model)
    expected = "DriftingCompliance(LinearDrift(start=0.8, end=0.2, begin=0, duration=10), unit='episode', at episode 0)"
    assert repr(model) == expected
    driver = SimulatedDriver(DriftingCompliance(lambda t: 2.0), 3)
    driver.start_episode(np.full(3, 1 / 3), seed=0)
    with pytest.raises(ValueError, match=r"At step 0 .*DriftingCompliance\(test_drift.*<lambda>, unit='step'"):
        driver.respond(0)


@pytest.mark.parametrize("seed", [1.5, True, "1", -1, [0, 1.5]])
def test_vector_reset_refuses_a_seed_that_is_not_an_integer(seed):
    venv = gym.make_vec("LaneChange-v0", num_envs=2, vectorization_mode="vector_entry_point")
    with pytest.raises(ValueError, match=r"seed(\[1\])? must be None"):
        venv.reset(seed=seed)


def test_vector_reset_takes_numpy_integer_seeds_as_the_same_ints_and_refuses_options_that_are_not_a_dict():
    venv = gym.make_vec("LaneChange-v0", num_envs=2, vectorization_mode="vector_entry_point")
    numpy_seeded, _ = venv.reset(seed=[np.int64(3), np.int32(4)])
    int_seeded, _ = venv.reset(seed=[3, 4])
    np.testing.assert_array_equal(numpy_seeded, int_seeded)
    with pytest.raises(ValueError, match=r"options=.*must be None or a dict"):
        venv.reset(options=5)
    with pytest.raises(ValueError, match=r"options=.*must be None or a dict"):
        LaneChangeEnv().reset(options=5)


def test_sb3_vec_env_refuses_to_set_or_call_on_some_sub_envs_only():
    venv = make_sb3_vec_env(2, seed=0).venv
    with pytest.raises(ValueError, match=r"set_attr\(indices=\[0\]\).*pass indices=None"):
        venv.set_attr("render_mode", None, indices=[0])
    with pytest.raises(ValueError, match=r"env_method\(indices=\[0\]\)"):
        venv.env_method("reset", indices=[0])
    assert venv.get_attr("num_envs", indices=[1]) == [2]
    calls = []
    venv.vector_env.count = lambda: calls.append(1) or len(calls)
    assert venv.env_method("count") == [1, 1] and calls == [1]  # one call, for both sub-envs


def test_a_render_mode_that_is_not_a_name_is_a_clear_error_through_gym_make():
    with pytest.raises(ValueError, match="render_mode must be None, 'rgb_array' or 'human', got 1"):
        gym.make("LaneChange-v0", render_mode=1)


def test_a_second_human_around_lane_change_is_refused_saying_how_to_set_its_compliance():
    with pytest.raises(ValueError, match=r"LaneChange-v0 already has a simulated human.*theta.*compliance"):
        HumanComplianceWrapper(gym.make("LaneChange-v0"), lambda observation: 1)
    wrapped = HumanComplianceWrapper(gym.make("CartPole-v1"), lambda observation: 1)
    with pytest.raises(ValueError, match="already has a simulated human"):
        HumanComplianceWrapper(wrapped, lambda observation: 1)
