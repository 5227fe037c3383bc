"""benchmarks.network_choice: validation episodes only, zoo files that differ only in the network, the choice rule."""

import dataclasses
import os

import pandas as pd
import pytest
import yaml
from stable_baselines3 import DQN

from benchmarks import network_choice
from benchmarks.adherence_map import map_specs
from benchmarks.algorithm_variants import stage_specs
from benchmarks.runner.paths import ROOT
from benchmarks.runner.specs import MAP_BUDGET, TEST_SEED_START, VALIDATION_SEED_START
from benchmarks.structural_edge.presets import transfer_specs
from sb3_adherence import AdherenceDQN, EgoAttentionExtractor
from sb3_adherence.zoo_config import read_zoo_hyperparameters


def test_no_run_meets_a_test_episode_or_an_earlier_training_seed():
    specs = network_choice.network_specs()
    budget = specs[0].budget
    assert {spec.budget for spec in specs} == {budget} and budget.n_timesteps == 40_000
    # The final evaluation is on more validation episodes, after the curves' and before any test set.
    assert budget.validation_seed_start == VALIDATION_SEED_START
    assert budget.validation_seeds[-1] < budget.test_seeds[0] and budget.test_seeds[-1] < TEST_SEED_START
    earlier = map_specs("full") + stage_specs("replication")
    earlier += transfer_specs("full")
    test_starts = {spec.budget.test_seed_start for spec in earlier} | {TEST_SEED_START, MAP_BUDGET.test_seed_start}
    assert all(start > budget.test_seeds[-1] for start in test_starts)
    trained = [spec for spec in specs if spec.definition.algo is not None]
    assert min(spec.seed for spec in trained) > max(spec.seed for spec in earlier)
    assert {spec.zoo_set for spec in trained} == {"tuned", "attention"} and len(trained) == 4 * network_choice.N_SEEDS
    assert {spec.preset for spec in specs} == {"network_choice"}
    other_env = network_choice.network_specs(dataclasses.replace(budget, env_id="LaneChangeSituations-v0"))
    assert {spec.preset for spec in other_env} == {"network_choice_LaneChangeSituations-v0"}


@pytest.mark.parametrize("algo", ["adherence_dqn", "dqn"])
def test_the_attention_zoo_files_differ_from_the_tuned_ones_only_in_the_network(algo):
    def entry(zoo_set):
        with open(os.path.join(ROOT, "zoo_configs", zoo_set, f"{algo}.yml")) as file:
            return yaml.safe_load(file)["LaneChange-v0"]

    tuned, attention = entry("tuned"), entry("attention")
    assert tuned.pop("policy_kwargs") != attention.pop("policy_kwargs")
    assert tuned == attention
    path = os.path.join(ROOT, "zoo_configs", "attention", f"{algo}.yml")
    kwargs, _, _ = read_zoo_hyperparameters(path, "LaneChange-v0", DQN if algo == "dqn" else AdherenceDQN)
    assert kwargs["policy_kwargs"]["features_extractor_class"] is EgoAttentionExtractor


def runs_table(returns):
    """A tidy table of final-validation returns: {method: [one per seed]}."""
    return pd.DataFrame([
        {"theta": 0.5, "method": method, "seed": seed, "timesteps": 40_000, "split": network_choice.FINAL_SPLIT,
         "return": value}
        for method, values in returns.items() for seed, value in enumerate(values)
    ])  # fmt: skip


@pytest.mark.parametrize(
    ("attention_gain", "expected"), [((1.0, 1.0), "ego-attention"), ((1.0, -1.0), "MLP"), ((-1.0, -1.0), "MLP")]
)
def test_attention_is_chosen_only_where_it_beats_the_mlp_for_both_learners(attention_gain, expected):
    mlp = [-30.0, -29.0, -28.0, -27.0]
    returns = {"adherence_dqn": mlp, "regular_dqn": mlp}
    for gain, method in zip(attention_gain, ("adherence_dqn_attention", "regular_dqn_attention"), strict=True):
        returns[method] = [value + gain for value in mlp]
    assert network_choice.network_choice(runs_table(returns)) == expected


def test_the_tiny_budget_runs_every_method_on_validation_episodes_and_reports(tmp_path):
    network_choice.main(["--tiny", "--n-seeds", "2", "--workers", "1", "--bootstrap-reps", "200",
                         "--results-dir", str(tmp_path)])  # fmt: skip
    runs = pd.read_csv(tmp_path / "network_choice_runs.csv")
    assert set(runs["split"]) == {"validation", network_choice.FINAL_SPLIT}
    learned = runs[runs["method"].isin([m for methods in network_choice.NETWORKS.values() for m in methods.values()])]
    assert learned.groupby("method")["seed"].nunique().eq(2).all() and learned["method"].nunique() == 4
    assert (learned["n_updates"] > 0).all()
    assert set(learned[learned["method"].str.endswith("attention")]["zoo_set"]) == {"attention"}
    assert {"baseline", "constant_left", "constant_keep", "constant_right"} <= set(runs["method"])
    report = (tmp_path / "network_choice.md").read_text()
    assert "No test episode was run" in report and "**Choice by the pre-registered rule**" in report
    assert "Best rule on the final-validation episodes:" in report and "the driver alone" in report
    assert "| CPU s per run |" in report
    assert (tmp_path / "network_choice_curves.png").stat().st_size > 0
