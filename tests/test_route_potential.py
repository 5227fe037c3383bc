"""The missed-turn detour's potential-based shaping (envs/lane_change/shaping.py) and the runner's methods using it."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from sb3_adherence.envs.lane_change.kinematics import OBS_EGO_LANE
from sb3_adherence.envs.lane_change.logic import RIGHT_TURN, STRAIGHT
from sb3_adherence.envs.lane_change.shaping import OBS_EGO_DESTINATION, RoutePotentialShaping
from sb3_adherence.envs.lane_change.vector import make_sb3_vec_env

GAMMA = 0.95


def situations_vec_env(n_envs: int = 4, **config) -> RoutePotentialShaping:
    venv = make_sb3_vec_env(n_envs, seed=11, scenario="situations", config=config or None, theta=0.5)
    return RoutePotentialShaping(venv, gamma=GAMMA)


def test_the_potential_follows_the_envs_own_lane_and_destination():
    # Against the state, not the observation: the changes to the nearest lane of the destination, 45 each.
    from stable_baselines3.common.vec_env import DummyVecEnv

    env = gym.make("LaneChangeSituations-v0", theta=0.5)
    shaped = RoutePotentialShaping(DummyVecEnv([lambda: env]), gamma=GAMMA)
    shaped.seed(0)  # unseeded, a rare drive set never needs two changes (seen once in CI); 220 of 220 seeds do
    layout, rng, seen = env.unwrapped.layout, np.random.default_rng(3), set()
    observations = shaped.reset()
    for _ in range(300):
        snapshot = env.unwrapped.snapshot()
        changes = min(abs(lane - snapshot.ego_lane) for lane in layout.destination_lanes(snapshot.ego_destination))
        assert shaped.potentials(observations)[0] == -45.0 * changes
        seen.add(changes)
        observations, _, _, _ = shaped.step(rng.integers(3, size=1))
    assert seen == {0, 1, 2}


def test_the_potential_is_the_detour_per_change_still_to_make():
    shaped = situations_vec_env(1)
    observations = np.zeros((8, shaped.observation_space.shape[0]), dtype=np.float32)
    for row, (lane, destination) in enumerate((lane, destination) for destination in (STRAIGHT, RIGHT_TURN)
                                              for lane in range(4)):  # fmt: skip
        observations[row, OBS_EGO_LANE], observations[row, OBS_EGO_DESTINATION] = lane / 3, destination
    # The situations' detour is 90 and the most changes a drive needs is 2 (lane 0 to lane 2, lane 3 to lane 1).
    np.testing.assert_allclose(shaped.potentials(observations), [0, 0, -45, -90, -90, -45, 0, 0])


@pytest.mark.parametrize("time_limit_s", [120.0, 6.0])
def test_the_added_rewards_of_a_drive_telescope_to_its_potentials(time_limit_s):
    # Shaped and plain envs of the same seeds, the same random actions: per drive, the discounted sum of the added
    # rewards is gamma**T phi(last) - phi(first), phi(last) = 0 where the drive ended (stop line or crash).
    n_envs, rng = 4, np.random.default_rng(0)
    shaped, plain = situations_vec_env(n_envs, time_limit_s=time_limit_s), make_sb3_vec_env(
        n_envs, seed=11, scenario="situations", config={"time_limit_s": time_limit_s}, theta=0.5)
    observations = shaped.reset()
    np.testing.assert_array_equal(observations, plain.reset())
    first = shaped.potentials(observations)
    added, steps, checked = np.zeros(n_envs), np.zeros(n_envs, dtype=int), {"ended": 0, "cut": 0}
    expected = "cut" if time_limit_s < 10 else "ended"
    while checked[expected] < 3 and steps.sum() < 20_000:
        actions = rng.integers(3, size=n_envs)
        shaped.step_async(actions)
        plain.step_async(actions)
        observations, shaped_rewards, dones, infos = shaped.step_wait()
        _, rewards, _, _ = plain.step_wait()
        added += GAMMA**steps * (shaped_rewards - rewards)
        steps += 1
        for i in np.flatnonzero(dones):
            cut = infos[i]["TimeLimit.truncated"]
            last = shaped.potentials(infos[i]["terminal_observation"][None])[0] if cut else 0.0
            assert added[i] == pytest.approx(GAMMA ** steps[i] * last - first[i], abs=1e-3)
            checked["cut" if cut else "ended"] += 1
            added[i], steps[i], first[i] = 0.0, 0, shaped.potentials(observations[i][None])[0]
    assert checked[expected] >= 3


def test_shaping_refuses_an_env_without_a_destination_or_a_detour():
    with pytest.raises(ValueError, match="situation_observation False and missed_route_penalty 0"):
        RoutePotentialShaping(make_sb3_vec_env(1, seed=0, theta=0.5), gamma=GAMMA)
    with pytest.raises(ValueError, match="missed_route_penalty 0.0"):
        situations_vec_env(1, missed_route_penalty=0.0)
    with pytest.raises(ValueError, match="gamma is 1.5"):
        RoutePotentialShaping(make_sb3_vec_env(1, seed=0, scenario="situations", theta=0.5), gamma=1.5)


def wrappers(model) -> list:
    """The model's training env and the VecEnvs it wraps, outermost first."""
    chain, env = [model.get_env()], model.get_env()
    while hasattr(env, "venv"):
        env = env.venv
        chain.append(env)
    return chain


@pytest.mark.parametrize("preset", ["tiny", "long_norm_horizon"])
def test_a_route_potential_method_trains_shaped_with_its_gamma_in_its_own_cache_key(preset):
    # tiny: one env, no normalization (zoo set situations); long_norm_horizon: the chosen setting's 8 envs with the
    # rewards normalized outside the shaping, both at the learner's gamma.
    from stable_baselines3.common.vec_env import VecNormalize

    from benchmarks import scenario_selection as selection
    from benchmarks.runner import models
    from benchmarks.runner.cache import inputs_fingerprint

    learned = ("adherence_dqn", "adherence_dqn_route_potential")
    specs = {spec.method: spec for spec in selection.candidate_specs(preset, selection.BUDGETS[preset],
                                                                     "situations_crash", (0,), learned)}
    spec = specs["adherence_dqn_route_potential"]
    model, env_kwargs, _ = models.build_model(spec)
    # The test episodes are played on a gymnasium env (the shaping is a VecEnv wrapper): the env's own reward.
    evaluation = models.final_evaluation_env(model, spec.theta, env_kwargs, spec.budget.env_id)
    assert isinstance(evaluation, gym.Env) and not isinstance(evaluation.unwrapped, RoutePotentialShaping)
    chain = wrappers(model)
    shaping = [env for env in chain if isinstance(env, RoutePotentialShaping)]
    assert len(shaping) == 1 and shaping[0].gamma == model.gamma
    normalized = [index for index, env in enumerate(chain) if isinstance(env, VecNormalize)]
    if preset == "long_norm_horizon":
        assert model.n_envs == 8 and model.gamma == 0.99
        assert normalized == [0] and chain[0].gamma == model.gamma and chain[1] is shaping[0]
    else:
        assert not normalized
    plain, _, _ = models.build_model(specs["adherence_dqn"])
    assert not any(isinstance(env, RoutePotentialShaping) for env in wrappers(plain))
    assert inputs_fingerprint(specs["adherence_dqn"]) != inputs_fingerprint(specs["adherence_dqn_route_potential"])
