"""The scenario map: its design (fresh seeds and episodes, the rules), its report from the cache, its clear refusals."""

import dataclasses
import os
import subprocess
import sys

import pandas as pd
import pytest
from timeouts import BENCHMARK_TIMEOUT_S

from benchmarks import adherence_map, algorithm_variants, dynamic_compliance, paper_table, scenario_map
from benchmarks import scenario_selection as selection
from benchmarks.runner.maps import MapPreset
from benchmarks.runner.specs import RULE_METHODS, SITUATION_RULE_METHODS
from benchmarks.structural_edge import presets as structural_edge
from benchmarks.structural_edge.stages import DRIVE_SEED_START

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def earlier_specs():
    """Every run of the benchmarks that came before the scenario map."""
    edge = structural_edge.PRESETS["full"]
    return [
        *paper_table.paper_table_specs("paper"),
        *paper_table.paper_table_specs("quick"),
        *adherence_map.map_specs("full"),
        *adherence_map.map_specs("dense_validation"),
        *algorithm_variants.stage_specs("selection"),
        *algorithm_variants.stage_specs("replication"),
        *dynamic_compliance.dynamic_specs("full"),
        *structural_edge.transfer_specs("full"),
        *structural_edge.offline_specs("full", edge.conservative_weights, fine_tune=True),
    ]


def episode_seeds(budget):
    return set(budget.test_seeds) | set(budget.validation_seeds)


@pytest.mark.parametrize("scenario", ["situations", "paper_scenario"])
def test_each_scenario_uses_training_seeds_and_episodes_no_earlier_result_used(scenario):
    earlier = earlier_specs()
    specs = scenario_map.scenario_specs(scenario)
    trained = {spec.seed for spec in specs if spec.definition.algo is not None}
    assert len(trained) == 10 and not trained & {spec.seed for spec in earlier if spec.definition.algo is not None}
    used = set().union(*(episode_seeds(budget) for budget in {spec.budget for spec in earlier}))
    edge = structural_edge.PRESETS["full"]
    drives = range(DRIVE_SEED_START, DRIVE_SEED_START + (edge.first_seed + edge.n_seeds) * edge.n_drives)
    budget = scenario_map.SCENARIOS[scenario].budget
    assert budget.n_test_episodes >= 300 and not episode_seeds(budget) & (used | set(drives))


def test_the_situations_scenario_runs_its_env_with_every_rule_and_the_two_scenarios_stay_apart():
    situations, paper = scenario_map.SCENARIOS["situations"], scenario_map.SCENARIOS["paper_scenario"]
    chosen = selection.BUDGETS[selection.CHOSEN_PRESET]  # the learner setting chosen on validation episodes
    assert (situations.budget.env_id, situations.budget.zoo_set) == ("LaneChangeSituations-v0", chosen.zoo_set)
    assert situations.budget.n_timesteps == chosen.n_timesteps and situations.budget.keep_best == chosen.keep_best
    assert (paper.budget.env_id, paper.budget.zoo_set) == ("LaneChange-v0", "tuned")
    assert situations.rules == (*RULE_METHODS, *SITUATION_RULE_METHODS) and paper.rules == RULE_METHODS
    for preset in (situations, paper):
        assert preset.thetas == (0.1, 0.2, 0.3, 0.5, 1.0) and preset.n_seeds == 10
    assert not episode_seeds(situations.budget) & episode_seeds(paper.budget)
    methods = {spec.method for spec in scenario_map.scenario_specs("situations")}
    assert methods == {"baseline", "adherence_dqn", "regular_dqn", *situations.rules}


def test_the_replication_is_the_situations_map_at_theta_0_1_on_seeds_and_episodes_no_result_used():
    replication, situations = scenario_map.SCENARIOS["situations_replication"], scenario_map.SCENARIOS["situations"]
    fresh = {"test_seed_start": 18_000_000, "validation_seed_start": 19_000_000, "n_test_episodes": 2000}
    assert replication.budget == dataclasses.replace(situations.budget, **fresh)
    assert (replication.thetas, replication.rule_theta, replication.n_seeds) == ((0.1,), 0.1, 10)
    assert replication.rules == situations.rules and situations.rule_theta == 0.5
    earlier = [*earlier_specs(), *(spec for name in ("situations", "paper_scenario")
                                   for spec in scenario_map.scenario_specs(name))]  # fmt: skip
    seeds = tuple(range(selection.SEEDS[0], selection.SEEDS[0] + 10))  # more than any selection ran
    earlier += [spec for name, budget in selection.BUDGETS.items() for spec in selection.all_specs(name, budget, seeds)]
    reserved_seeds, reserved_episodes = range(800, 810), range(16_000_000, 18_000_000)  # for a setting chosen at 0.5
    specs = scenario_map.scenario_specs("situations_replication")
    trained = {spec.seed for spec in specs if spec.definition.algo is not None}
    earlier_trained = {spec.seed for spec in earlier if spec.definition.algo is not None}
    assert len(trained) == 10 and not trained & (earlier_trained | set(reserved_seeds))
    used = set().union(*(episode_seeds(budget) for budget in {spec.budget for spec in earlier}))
    assert not episode_seeds(replication.budget) & (used | set(reserved_episodes))
    assert {spec.method for spec in specs} == {"baseline", "adherence_dqn", "regular_dqn", *replication.rules}


def test_a_scenario_that_cannot_run_here_says_why(monkeypatch):
    missing = dataclasses.replace(scenario_map.SCENARIOS["tiny"].budget, zoo_set="no_such_set")
    monkeypatch.setitem(scenario_map.SCENARIOS, "tiny", MapPreset(missing, (0.5,), 2, (), ()))
    assert scenario_map.unavailable_reason("tiny") == "there is no zoo_configs/no_such_set/adherence_dqn.yml"
    unregistered = dataclasses.replace(missing, env_id="NoSuchEnv-v0")
    monkeypatch.setitem(scenario_map.SCENARIOS, "tiny", MapPreset(unregistered, (0.5,), 2, (), ()))
    assert scenario_map.unavailable_reason("tiny") == "the env NoSuchEnv-v0 is not registered"


def map_arguments(results_dir, *extra):
    return ["--scenarios", "tiny", "--results-dir", str(results_dir), "--bootstrap-reps", "100", *extra]


def table_rows(markdown: str) -> list[list[str]]:
    """The cells of the body rows of the one markdown table in ``markdown`` (its header and rule left out)."""
    return [line.strip("|").split("|") for line in [line for line in markdown.splitlines() if line.startswith("|")][2:]]


def test_tiny_scenario_map_runs_every_method_and_reports_the_rules_against_adherence_dqn(tmp_path, capsys):
    command = [sys.executable, "-m", "benchmarks.scenario_map", *map_arguments(tmp_path, "--workers", "1")]
    result = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=BENCHMARK_TIMEOUT_S)
    assert result.returncode == 0, result.stderr[-3000:]
    cache = tmp_path / "runs" / "scenario_map_tiny"
    made = {name: os.path.getmtime(cache / name) for name in os.listdir(cache)}
    # the driver alone, 2 DQNs x 2 seeds (each with its model), each rule at theta 0.5
    assert len(made) == 1 + 2 * 2 * 2 + len(RULE_METHODS)

    runs = pd.read_csv(tmp_path / "scenario_map_tiny_runs.csv")
    assert list(runs.columns[:6]) == ["scenario", "theta", "method", "seed", "timesteps", "split"]
    assert {"n_episodes", "return", "commit", "command", "machine"} <= set(runs.columns)
    assert set(runs["scenario"]) == {"tiny"} and set(runs["method"]) == {"baseline", "adherence_dqn", "regular_dqn",
                                                                         *RULE_METHODS}  # fmt: skip
    test = runs[runs["split"] == "test"]
    assert (test["n_episodes"] == 2).all() and not test.duplicated(["method", "seed", "theta"]).any()

    report = (tmp_path / "scenario_map_tiny.md").read_text()
    assert "## Scenario `tiny`: LaneChange-v0, zoo set `tuned`" in report
    must_show = report.split("minus each rule that needs no learning")[1].split("###")[0]
    assert all(f"| {rule} |" in must_show for rule in RULE_METHODS)
    assert "| IQM difference | IQM: CI excludes 0 | mean difference | mean: CI excludes 0 | n |" in must_show
    assert "P(A > B)" in report and "| Rule: constant_left | 0.5 | 1 |" in report
    sources = report.split("Where each run's difference from the best rule")[1].split("###")[0]
    parts, terms = sources.split("split by reward term")
    rows = table_rows(parts)
    assert len(rows) == 2  # AdherenceDQN's two seeds; the parts add up to each run's difference (to rounding)
    assert all(abs(float(row[1]) - float(row[2]) - float(row[3])) <= 0.011 for row in rows)
    header = next(line for line in terms.splitlines() if line.startswith("| training seed"))
    assert header == "| training seed | difference | speed | lane_change | safety | missed_lane_change |"  # no route
    term_rows = table_rows(terms)
    assert [row[:2] for row in term_rows] == [row[:2] for row in rows]  # the same runs and differences
    assert all(abs(float(row[1]) - sum(float(value) for value in row[2:])) <= 0.03 for row in term_rows)
    shares = report.split("### The test episodes' share of the uncertainty")[1].split("##")[0]
    rows = [line.strip("|").split("|") for line in shares.splitlines() if line.startswith("| 0.5 ")]
    best = report.split("Where each run's difference from the best rule (")[1].split(")")[0]
    assert [row[1].strip() for row in rows] == [f"AdherenceDQN (estimated theta) - {best}", f"Regular DQN - {best}",
                                                "AdherenceDQN (estimated theta) - Regular DQN"]  # fmt: skip
    assert all(row[3].split("[")[0] == row[5].split("[")[0] for row in rows)  # one point, two CIs
    assert (tmp_path / "scenario_map_tiny_curves.png").stat().st_size > 0

    scenario_map.main(map_arguments(tmp_path, "--estimate-only"))  # from the cache: nothing redone
    assert {name: os.path.getmtime(cache / name) for name in made} == made
    assert "whole report (11 runs)" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("arguments", "message"),
    [(["--thetas", "0.4"], "--thetas must be among scenario tiny's thetas"),
     (["--scenarios", "tiny", "paper_scenario"], "--scenarios must be of one report")],
)  # fmt: skip
def test_the_map_refuses_thetas_outside_a_scenario_and_scenarios_of_two_reports(tmp_path, capsys, arguments, message):
    with pytest.raises(SystemExit) as refused:
        scenario_map.main(map_arguments(tmp_path, *arguments))
    assert refused.value.code == 2 and message in capsys.readouterr().err
    assert not (tmp_path / "runs").exists()
