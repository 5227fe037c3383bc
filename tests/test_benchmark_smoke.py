"""The paper-table benchmark runs every method end to end for a few hundred steps, locally and as Ray tasks."""

import csv
import os
import subprocess
import sys

import pandas as pd
import pytest
from timeouts import BENCHMARK_TIMEOUT_S

from benchmarks.runner.models import run
from benchmarks.runner.provenance import run_commits_markdown
from benchmarks.runner.specs import RULE_METHODS, Budget, make_specs

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TRAINED = {"regular_dqn", "full_compliance_dqn", "adherence_dqn_oracle", "adherence_dqn"}


def run_smoke(results_dir, *extra):
    command = [sys.executable, "-m", "benchmarks.paper_table", "--preset", "smoke", "--results-dir", str(results_dir)]
    command += ["--bootstrap-reps", "200"]  # CIs of two seeds: a small bootstrap is as good and much faster
    result = subprocess.run([*command, *extra], cwd=ROOT, capture_output=True, text=True, timeout=BENCHMARK_TIMEOUT_S)
    assert result.returncode == 0, result.stderr[-3000:]
    return result


def test_paper_table_smoke_preset_trains_every_method_and_resumes(tmp_path):
    run_smoke(tmp_path)
    with open(tmp_path / "paper_table_smoke.csv") as file:
        rows = [row for row in csv.DictReader(file) if row["metric"] == "travel_time"]
    assert {row["method"] for row in rows} == {"baseline", *TRAINED, *RULE_METHODS}
    assert all(float(row["iqm_low"]) <= float(row["iqm"]) <= float(row["iqm_high"]) for row in rows)
    for name in ("paper_table_smoke.md", "learning_curves_smoke.png", "theta_sweep_smoke.png"):
        assert (tmp_path / name).stat().st_size > 0
    # Every learned result stands next to the best rule that needs no learning.
    assert "| Best rule: " in (tmp_path / "paper_table_smoke.md").read_text()
    assert "- AdherenceDQN (estimated theta) - best rule " in (tmp_path / "paper_table_smoke.md").read_text()
    assert "AdherenceDQN - best rule, return" in (tmp_path / "theta_sweep_smoke.md").read_text()

    runs = pd.read_csv(tmp_path / "paper_table_smoke_runs.csv")
    assert {"theta", "method", "seed", "timesteps", "split", "return", "travel_time", "average_speed_kmh",
            "crashed", "commit", "command", "machine"} <= set(runs.columns)  # fmt: skip
    assert not runs.duplicated(["theta", "method", "seed", "timesteps", "split"]).any()
    test = runs[runs["split"] == "test"]
    trained = test[test["method"].isin(TRAINED)]
    # Every learner took gradient steps, and they learnt different policies (the returns are not all one value).
    assert (trained["n_updates"] > 0).all()
    assert trained["return"].round(6).nunique() > 1
    # Learning curves on validation episodes at two step counts per trained run.
    validation = runs[(runs["split"] == "validation") & runs["method"].isin(TRAINED)]
    assert validation.groupby(["method", "seed"])["timesteps"].nunique().eq(2).all()

    cached = sorted(os.listdir(tmp_path / "runs" / "smoke"))
    # baseline + 4 methods x 2 seeds (each with its model) + one run of each rule; the sweep at theta 0.5 reuses them
    assert len(cached) == 1 + 2 * 8 + len(RULE_METHODS)
    # A second call finds every run in the cache and redoes none of them.
    before = {name: os.path.getmtime(tmp_path / "runs" / "smoke" / name) for name in cached}
    run_smoke(tmp_path)
    assert before == {name: os.path.getmtime(tmp_path / "runs" / "smoke" / name) for name in cached}


def test_paper_table_smoke_preset_runs_as_ray_tasks(tmp_path):

    run_smoke(tmp_path, "--executor", "ray", "--workers", "2", "--no-sweep")
    runs = pd.read_csv(tmp_path / "paper_table_smoke_runs.csv")
    assert set(runs["method"]) == {"baseline", *TRAINED, *RULE_METHODS}
    assert len(os.listdir(tmp_path / "runs" / "smoke")) == 1 + 2 * 8 + len(RULE_METHODS)  # models from Ray tasks too
    assert (tmp_path / "paper_table_smoke.md").stat().st_size > 0


def test_a_run_without_gradient_steps_warns():
    budget = Budget("tuned", 20, 1, 1, n_curve_points=1)  # the zoo file's learning_starts is 1000
    (spec,) = make_specs("warn", budget, "regular_dqn", [0.5], [0])
    with pytest.warns(UserWarning, match="takes no gradient step"):
        result = run(spec)
    assert result["n_updates"] == 0 and len(result["test"]) == 1


def test_compliance_drift_benchmark_runs_on_a_short_drift(tmp_path):
    command = [sys.executable, "-m", "benchmarks.compliance_drift", "--seeds", "2", "--steps", "600", "--drift-begin",
               "200", "--drift-duration", "100", "--every", "50", "--workers", "1"]  # fmt: skip
    result = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=BENCHMARK_TIMEOUT_S)
    assert result.returncode == 0, result.stderr[-3000:]
    # One row per method, each phase's error as mean [CI] across the two seeds.
    rows = [line for line in result.stdout.splitlines() if line.startswith(("| constant", "| contextual"))]
    assert len(rows) == 5 and all("(n=2)" in row for row in rows)


def test_a_report_names_every_commit_of_its_runs_with_their_count():
    assert run_commits_markdown(["abc1234"] * 3) == "- runs made at commit(s): abc1234 (3)"
    mixed = run_commits_markdown(["bbb2222", "abc1234", "bbb2222"])
    assert mixed.startswith("- runs made at commit(s): abc1234 (1), bbb2222 (2) (")
    assert "should reproduce" in mixed
