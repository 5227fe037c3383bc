import dataclasses
import math

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import sb3_adherence  # noqa: F401  (registers LaneChange-v0)
from sb3_adherence.envs.lane_change import LaneChangeConfig, LaneChangeEnv

KEYS = LaneChangeConfig.names()
CHECKS = {spec.name: spec.metadata["check"] for spec in dataclasses.fields(LaneChangeConfig)}


def test_every_key_has_a_default_a_unit_and_a_check_and_the_env_reads_them():
    defaults = LaneChangeEnv.default_config()
    assert set(defaults) == set(KEYS) == set(LaneChangeConfig.units())
    env = LaneChangeEnv(config={"road_length": 250.0})
    assert env.config["road_length"] == 250.0 and env.layout.road_length == 250.0
    assert env.config.reward_weights().desired_speed == pytest.approx(55.0 / 3.6)
    with pytest.raises(KeyError, match="No LaneChangeEnv config key"):
        env.config["nope"]


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"safety_check": "no"}, "'safety_check' must be True or False"),
        ({"safety_check": 1}, "'safety_check' must be True or False"),
        ({"theta": True}, "'theta' must be a probability"),
        ({"theta": "0.5"}, "'theta' must be a probability"),
        ({"simulation_frequency": 10.0}, "'simulation_frequency' must be an integer >= 1"),
        ({"lanes_count": True}, "'lanes_count' must be an integer >= 2"),
        ({"road_length": float("nan")}, "'road_length' must be a finite number > 0"),
        ({"crash_penalty": -1.0}, "'crash_penalty' must be >= 0"),
        ({"fixed_vehicles": [[float("nan"), 1, 0]]}, "'fixed_vehicles'.*position \\(finite number"),
        ({"fixed_vehicles": [[50.0, 1.5, 0]]}, "'fixed_vehicles'.*lane \\(integer\\)"),
        ({"fixed_vehicles": [[50.0, 1, 2]]}, "'fixed_vehicles'.*destination"),
        ({"fixed_vehicles": [[2.0, 0, 0]]}, "overlaps the ego"),
        ({"fixed_vehicles": [[500.0, 1, 0]]}, "fixed_vehicles entry"),
        ({"fixed_vehicles": "none"}, "'fixed_vehicles' must be a list"),
        ({"initial_entrance_positions": [float("inf")]}, "initial_entrance_positions\\[0\\]"),
        ({"screen_width": 12.5}, "'screen_width' must be an integer"),
        ({"merge_zone_end": 290.0}, "merge must end before the solid-line zone"),
        ({"solid_zone_length": 400.0}, "solid_zone_length"),
    ],
)
def test_bad_values_name_the_key_its_type_and_range(overrides, message):
    with pytest.raises(ValueError, match=message):
        LaneChangeEnv(config=overrides)
    with pytest.raises(ValueError, match=message):
        gym.make("LaneChange-v0", config=overrides)


def test_configure_checks_and_applies_at_the_next_reset():
    env = LaneChangeEnv()
    with pytest.raises(ValueError, match="Unknown LaneChangeEnv config keys"):
        env.configure({"duration": 3})
    env.configure({"time_limit_s": 2.0})
    env.reset(seed=0)
    env.step(1)
    *_, truncated, _ = env.step(1)
    assert truncated


MAXIMA = {spec.name: spec.metadata["maximum"] for spec in dataclasses.fields(LaneChangeConfig)}


def check_value(key, value):
    """Whether LaneChangeConfig accepts ``value`` for a numeric ``key`` (None: the key is not numeric)."""
    check = CHECKS[key]
    if isinstance(value, bool) or not math.isfinite(value):
        return False
    if check == "int":
        return False if isinstance(value, float) else None
    if MAXIMA[key] is not None and value > MAXIMA[key]:
        return False
    ranges = {"positive": value > 0, "non_negative": value >= 0, "probability": 0 <= value <= 1, "rate": 0 < value <= 1}
    return {**ranges, "finite": True}.get(check)


NUMERIC_CHECKS = ("positive", "non_negative", "probability", "rate", "finite")
NUMERIC_KEYS = sorted(key for key, check in CHECKS.items() if check in NUMERIC_CHECKS)
# Keys whose valid range also depends on other keys (a stopped vehicle needs room in max_vehicles).
RELATED = {"road_length", "solid_zone_length", "merge_zone_start", "merge_zone_end", "entrance_upstream_length",
           "blocked_lane_probability"}


@settings(max_examples=150, deadline=None)
@given(
    key=st.sampled_from([key for key in NUMERIC_KEYS if key not in RELATED]),
    value=st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.booleans(), st.integers(-5, 5)),
)
def test_any_number_is_accepted_exactly_when_it_is_in_range(key, value):
    expected = check_value(key, value)
    if expected:
        assert LaneChangeConfig.from_dict({key: value})[key] == float(value)
    else:
        with pytest.raises(ValueError, match=repr(key)):
            LaneChangeConfig.from_dict({key: value})


def test_float32_softmax_baseline_is_renormalized_and_gym_make_works():
    rng = np.random.default_rng(0)

    def softmax_baseline(snapshot, layout):
        logits = rng.normal(size=3).astype(np.float32)
        probs = np.exp(logits) / np.exp(logits).sum()
        return probs.astype(np.float32)

    env = gym.make("LaneChange-v0", baseline=softmax_baseline, theta=0.0)
    _, info = env.reset(seed=0)
    assert abs(info["baseline_probs"].sum() - 1.0) < 1e-12
    for _ in range(20):
        *_, terminated, truncated, info = env.step(1)
        assert abs(info["next_baseline_probs"].sum() - 1.0) < 1e-12
        if terminated or truncated:
            break


def test_baseline_that_is_not_a_distribution_is_a_clear_error():
    env = LaneChangeEnv(baseline=lambda snapshot, layout: np.array([0.5, 0.2, 0.2]))
    with pytest.raises(ValueError, match="config key 'baseline'.*sum to 1"):
        env.reset(seed=0)


def test_stepping_before_reset_or_after_the_end_is_a_clear_error():
    env = LaneChangeEnv(config={"time_limit_s": 1.0})
    with pytest.raises(RuntimeError, match="before reset"):
        env.step(1)
    env.reset(seed=0)
    *_, truncated, _ = env.step(1)
    assert truncated
    with pytest.raises(RuntimeError, match="after the episode ended.*call reset"):
        env.step(1)
    env.reset(seed=0)
    env.step(1)  # a new episode steps again
