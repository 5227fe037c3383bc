"""The recommenders that need no learning as runner methods: their runs, their cache keys, the best of them."""

import dataclasses

import gymnasium as gym
import numpy as np
import pandas as pd
import pytest

from benchmarks import adherence_map, algorithm_variants, dynamic_compliance, paper_table, scenario_check
from benchmarks.runner import stats
from benchmarks.runner.cache import inputs_fingerprint
from benchmarks.runner.models import zoo_hyperparameters
from benchmarks.runner.rule_comparison import best_rule, minus_rule
from benchmarks.runner.specs import METHODS, RULE_METHODS, SITUATION_RULE_METHODS, TINY_BUDGET, rule_specs
from benchmarks.structural_edge import presets as structural_edge
from sb3_adherence.envs.lane_change import recommenders
from sb3_adherence.envs.lane_change.logic import LEFT
from sb3_adherence.envs.lane_change.recommenders import RULES, fastest_straight_lane
from sb3_adherence.evaluation import run_driver_alone, run_episodes


def test_the_rule_methods_are_the_runners_recommenders_and_the_scenario_check_uses_them():
    assert set(RULE_METHODS + SITUATION_RULE_METHODS) == set(RULES)
    assert all(METHODS[name].recommender == name and METHODS[name].algo is None for name in RULE_METHODS)
    assert scenario_check.RECOMMENDERS is recommenders.RECOMMENDERS


def tiny_env(theta):
    _, env_kwargs, _ = zoo_hyperparameters("tuned", "adherence_dqn")
    return gym.make("LaneChange-v0", **{**env_kwargs, "theta": theta})


@pytest.mark.parametrize(
    ("rule", "recommend"),
    [("constant_left", lambda env: lambda observation: LEFT),
     ("fastest_straight_lane", lambda env: lambda observation: fastest_straight_lane(env.unwrapped.snapshot(),
                                                                                    env.unwrapped.layout))],
)  # fmt: skip
def test_a_rule_run_is_run_episodes_with_that_recommender_on_the_same_seeds(rule, recommend):
    (spec,) = [spec for spec in rule_specs("tiny", TINY_BUDGET, [0.3]) if spec.method == rule]
    result = spec.execute()
    assert spec.seed == 0 and result["n_timesteps"] == 0 and result["n_updates"] == 0
    env = tiny_env(0.3)
    assert result["test"] == run_episodes(recommend(env), env, TINY_BUDGET.test_seeds)
    (point,) = result["curve"]
    env = tiny_env(0.3)
    assert point["timesteps"] == 0 and point["episodes"] == run_episodes(
        recommend(env), env, TINY_BUDGET.validation_seeds
    )


def test_the_driver_follows_a_rule_with_probability_theta():
    (ignored,) = [s for s in rule_specs("tiny", TINY_BUDGET, [0.0]) if s.method == "constant_right"]
    _, env_kwargs, _ = zoo_hyperparameters("tuned", "adherence_dqn")
    assert ignored.execute()["test"] == run_driver_alone(env_kwargs, TINY_BUDGET.test_seeds)
    followed = {s.method: s.execute()["test"] for s in rule_specs("tiny", TINY_BUDGET, [1.0])}
    assert followed["constant_right"] != followed["constant_left"]


#: Fingerprints from the ``inputs`` fields of committed cache files (benchmarks/results/runs/), made before the rules
#: were methods: adding methods must leave every existing run's cache key as it was.
COMMITTED_FINGERPRINTS = {
    "quick/baseline_theta0.5_seed0": "90a28292f7dbe79c",
    "quick/adherence_dqn_theta0.5_seed0": "257a9a292ae058b4",
    "full/regular_dqn_paper_hp_theta0.3_seed100": "7e47f9fb6263494c",
    "algorithm_variants_selection/adherence_dqn_double_theta0.2_seed100": "12f5386f8fa70874",
    "dynamic_compliance_full/regular_dqn_theta0.5_compliance-contextual_seed200": "ce5b8cbe522406f1",
    "structural_edge_full/transfer_adherence_dqn_theta0.5_seed300": "99bf0693712f1ecc",
    "structural_edge_full/adherence_dqn_offline_theta0.5_seed300_alpha0": "42aaee1e1034f045",
}


def test_adding_the_rules_leaves_the_committed_runs_fingerprints_as_they_were():
    edge = structural_edge.PRESETS["full"]
    specs = [
        *paper_table.paper_table_specs("quick"),
        *adherence_map.map_specs("full"),
        *algorithm_variants.stage_specs("selection"),
        *dynamic_compliance.dynamic_specs("full"),
        *structural_edge.transfer_specs("full"),
        *structural_edge.offline_specs("full", edge.conservative_weights, fine_tune=False),
    ]
    found = {f"{spec.preset}/{spec.name}": inputs_fingerprint(spec) for spec in specs}
    found = {key: fingerprint for key, fingerprint in found.items() if key in COMMITTED_FINGERPRINTS}
    assert found == COMMITTED_FINGERPRINTS
    rules = [spec for spec in specs if spec.method in RULE_METHODS]
    assert rules and not {inputs_fingerprint(spec) for spec in rules} & set(COMMITTED_FINGERPRINTS.values())


def test_the_best_rule_has_the_highest_return_and_a_learned_method_minus_it_keeps_its_ci_across_seeds():
    runs = pd.DataFrame(
        [{"method": rule, "theta": 0.5, "seed": 0, "split": "test", "return": value}
         for rule, value in zip(RULE_METHODS, (-30.0, -35.0, -50.0, -31.0, -29.5, -40.0), strict=True)]
        + [{"method": "adherence_dqn", "theta": 0.5, "seed": seed, "split": "test", "return": value}
           for seed, value in enumerate((-28.0, -29.0, -31.0, -27.5, -30.0))]
    )  # fmt: skip
    assert best_rule(runs, 0.5) == ("fastest_straight_lane", -29.5)
    assert best_rule(runs, 0.3) is None
    scores = stats.run_scores(runs, "return", method="adherence_dqn", theta=0.5, split="test")
    shifted, plain = minus_rule(scores, -29.5), stats.aggregate(scores)
    assert shifted.n == 5
    np.testing.assert_allclose([shifted.point, shifted.low, shifted.high], np.array([plain.point, plain.low,
                                                                                      plain.high]) + 29.5)  # fmt: skip


def test_the_budgets_env_id_is_in_the_cache_key_only_where_it_is_not_lane_change_and_reaches_the_run():
    (spec,) = [spec for spec in rule_specs("tiny", TINY_BUDGET, [0.3]) if spec.method == "constant_left"]
    other = dataclasses.replace(spec, budget=dataclasses.replace(TINY_BUDGET, env_id="Other-v0"))
    same = dataclasses.replace(spec, budget=dataclasses.replace(TINY_BUDGET, env_id="LaneChange-v0"))
    assert inputs_fingerprint(same) == inputs_fingerprint(spec) != inputs_fingerprint(other)
    with pytest.raises(Exception, match="Other-v0"):  # the zoo file has no section for it
        other.execute()


def test_a_planner_run_is_the_rollout_planner_on_its_rule_with_its_own_cache_key():
    from benchmarks import scenario_selection as selection
    from benchmarks.runner.specs import PLANNER_METHODS
    from sb3_adherence.envs.lane_change.planner import RolloutPlanner

    budget = selection.BUDGETS["tiny"]
    # The candidate whose two tiny test episodes the one-rollout planner plays differently from the rule.
    specs = {spec.method: spec for spec in selection.all_specs("tiny", budget, selection.SEEDS, ["destination_block"])}
    fingerprints = {inputs_fingerprint(specs[name]) for name in PLANNER_METHODS}
    assert len(fingerprints) == len(PLANNER_METHODS)
    assert not fingerprints & {inputs_fingerprint(specs[METHODS[name].recommender]) for name in PLANNER_METHODS}
    planner, rule = specs[PLANNER_METHODS[0]], specs[METHODS[PLANNER_METHODS[0]].recommender]
    # One rollout per recommendation keeps the test short; the run is the planner on the budget's test seeds.
    cheap = dataclasses.replace(planner, definition=dataclasses.replace(planner.definition, rollouts=1))
    result = cheap.execute()
    env = gym.make(budget.env_id, theta=cheap.theta, config=dict(cheap.env_config))
    expected = run_episodes(RolloutPlanner(RULES[rule.method], env, 1, cheap.seed), env, budget.test_seeds)
    assert result["test"] == expected
    assert result["test"] != rule.execute()["test"]
