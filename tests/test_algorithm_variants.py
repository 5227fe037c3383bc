"""benchmarks.algorithm_variants: which runs each stage makes and reuses, the selection rule, the models built."""

import os
import subprocess
import sys

import pandas as pd
import pytest
from timeouts import BENCHMARK_TIMEOUT_S

from benchmarks import algorithm_variants
from benchmarks.adherence_map import map_specs
from benchmarks.runner import stats
from benchmarks.runner.cache import inputs_fingerprint
from benchmarks.runner.models import build_model
from benchmarks.runner.specs import RULE_METHODS
from benchmarks.variants import AdherenceDQNVariant, DoubleDQN


def test_selection_reuses_the_maps_runs_of_the_plain_pair_and_runs_the_variants_apart():
    specs = algorithm_variants.stage_specs("selection")
    map_runs = {(s.method, s.theta, s.seed): inputs_fingerprint(s) for s in map_specs("full")}
    plain = [s for s in specs if s.method in algorithm_variants.PAIRS["plain"]]
    assert plain and all(s.preset == "full" for s in plain)
    (driver_alone,) = [s for s in specs if s.method == "baseline"]
    assert driver_alone.preset == "full" and inputs_fingerprint(driver_alone) in map_runs.values()
    assert all(map_runs[(s.method, s.theta, s.seed)] == inputs_fingerprint(s) for s in plain)
    rules = [s for s in specs if s.method in RULE_METHODS]
    assert len(rules) == 2 * len(RULE_METHODS) and all(map_runs[(s.method, s.theta, s.seed)] == inputs_fingerprint(s)
                                                      and s.preset == "full" for s in rules)  # fmt: skip
    variants = [s for s in specs if s not in plain and s != driver_alone and s not in rules]
    assert {s.preset for s in variants} == {"algorithm_variants_selection"}
    # 3 variant methods (regular_dqn is shared by two pairs and run once), 2 thetas, 5 seeds.
    assert len(variants) == 3 * 2 * 5 and len(set(variants)) == len(variants)


def test_replication_uses_seeds_and_episodes_no_other_benchmark_used():
    stage = algorithm_variants.STAGES["replication"]
    others = [s for s in map_specs("full")]
    assert stage.first_seed > max(s.seed for s in others)
    assert stage.budget.test_seed_start not in {s.budget.test_seed_start for s in others}
    assert stage.budget.validation_seed_start != others[0].budget.validation_seed_start


def row(pair, theta, point):
    difference = stats.Estimate(point, point - 1, point + 1, 5)
    return {"pair": pair, "theta": theta, "measure": "AUC", "difference": difference}


@pytest.mark.parametrize(
    ("double", "exploration", "expected"),
    [((3.0, 3.0), (2.0, 2.0), "double Q"), ((3.0, 0.0), (2.0, 2.0), "informative exploration"),
     ((0.0, 0.5), (0.5, 0.0), "none")],
)  # fmt: skip
def test_selection_rule_needs_a_gain_over_the_plain_pair_at_every_theta(double, exploration, expected):
    rows = [row("plain", 0.2, 1.0), row("plain", 0.3, 1.0)]
    rows += [row("double Q", t, v) for t, v in zip((0.2, 0.3), double, strict=True)]
    rows += [row("informative exploration", t, v) for t, v in zip((0.2, 0.3), exploration, strict=True)]
    assert algorithm_variants.selection_choice(rows, (0.2, 0.3)) == expected


def test_each_variant_builds_the_model_it_names():
    specs = {s.method: s for s in algorithm_variants.stage_specs("tiny") if s.seed == 0}
    regular_double = build_model(specs["regular_dqn_double"])[0]
    assert type(regular_double) is DoubleDQN
    adherence_double = build_model(specs["adherence_dqn_double"])[0]
    assert type(adherence_double) is AdherenceDQNVariant and adherence_double.double_q
    informative = build_model(specs["adherence_dqn_informative_exploration"])[0]
    assert informative.exploration == "informative" and not informative.double_q


def test_tiny_stage_runs_every_variant_end_to_end_and_reports_from_its_cache(tmp_path):
    command = [sys.executable, "-m", "benchmarks.algorithm_variants", "--stage", "tiny", "--results-dir", str(tmp_path),
               "--bootstrap-reps", "100"]  # fmt: skip
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    result = subprocess.run(command, cwd=root, capture_output=True, text=True, timeout=BENCHMARK_TIMEOUT_S)
    assert result.returncode == 0, result.stderr[-3000:]
    cache = tmp_path / "runs" / "algorithm_variants_tiny"
    made = {name: os.path.getmtime(cache / name) for name in os.listdir(cache)}
    # 5 methods (regular_dqn shared by two pairs), 2 seeds, each with its model; the driver alone once; each rule
    # at theta 0.3
    assert len(made) == 2 * 5 * 2 + 1 + len(RULE_METHODS)

    runs = pd.read_csv(tmp_path / "algorithm_variants_tiny_runs.csv")
    assert set(runs["method"]) == {"baseline", *RULE_METHODS} | {m for pair in algorithm_variants.PAIRS.values()
                                                                 for m in pair}  # fmt: skip
    assert set(runs.loc[runs["method"] == "baseline", "theta"]) == set(algorithm_variants.STAGES["tiny"].thetas)
    assert set(runs["split"]) == {"validation", "test"} and {"commit", "command", "machine"} <= set(runs.columns)
    report = (tmp_path / "algorithm_variants_tiny.md").read_text()
    assert all(f"| {pair} | 0.3 | AUC |" in report for pair in algorithm_variants.PAIRS)
    assert "The driver alone (one run" in report and "test episodes." in report
    assert "## Against the best recommender that needs no learning (test episodes)" in report
    assert "| AdherenceDQN (estimated theta) - best rule |" in report
    assert (tmp_path / "algorithm_variants_tiny_curves.png").stat().st_size > 0

    again = subprocess.run(
        [*command, "--estimate-only"], cwd=root, capture_output=True, text=True, timeout=BENCHMARK_TIMEOUT_S
    )
    assert again.returncode == 0 and {name: os.path.getmtime(cache / name) for name in made} == made
