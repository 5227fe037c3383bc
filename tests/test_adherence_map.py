"""The adherence map runs end to end on its tiny preset, fills in over several calls and resumes from its cache."""

import os
import subprocess
import sys

import pandas as pd
from timeouts import BENCHMARK_TIMEOUT_S

from benchmarks.runner.specs import RULE_METHODS

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def run_map(results_dir, *extra):
    command = [sys.executable, "-m", "benchmarks.adherence_map", "--preset", "tiny", "--results-dir", str(results_dir),
               "--bootstrap-reps", "100", *extra]  # fmt: skip
    result = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=BENCHMARK_TIMEOUT_S)
    assert result.returncode == 0, result.stderr[-3000:]
    return result


def test_tiny_map_fills_in_over_two_calls_and_writes_its_reports(tmp_path):
    # A first session runs part of the map: one theta, one seed, the two DQNs.
    run_map(tmp_path, "--thetas", "0.3", "--seeds", "1", "--methods", "regular_dqn", "adherence_dqn")
    cache = tmp_path / "runs" / "tiny"
    first = {name: os.path.getmtime(cache / name) for name in os.listdir(cache)}
    assert sorted(first) == ["adherence_dqn_theta0.3_seed0.json", "adherence_dqn_theta0.3_seed0.zip",
                             "regular_dqn_theta0.3_seed0.json", "regular_dqn_theta0.3_seed0.zip"]  # with its model

    result = run_map(tmp_path)  # the rest; the first session's runs are reused, not redone
    assert {name: os.path.getmtime(cache / name) for name in first} == first
    # baseline + 2 DQNs x 2 thetas x 2 seeds + paper hyperparameters (2 x 2 seeds) + initial_theta 0.9 (2 seeds)
    # + one run of each rule at each theta; each trained run with its model
    trained = 8 + 4 + 2
    assert len(os.listdir(cache)) == 1 + 2 * trained + 2 * len(RULE_METHODS)
    assert "full map (" in result.stdout and "h wall on 2 otherwise idle cores" in result.stdout

    runs = pd.read_csv(tmp_path / "adherence_map_tiny_runs.csv")
    required = {"theta", "method", "seed", "timesteps", "split", "return", "travel_time", "average_speed_kmh",
                "crashed", "commit", "command", "machine"}  # fmt: skip
    assert required <= set(runs.columns)
    assert not runs.duplicated(["theta", "method", "seed", "timesteps", "split"]).any()
    assert set(runs["split"]) == {"validation", "test"}
    dqn = runs[runs["method"].isin(["regular_dqn", "adherence_dqn"])]
    assert set(dqn[dqn["split"] == "validation"]["timesteps"]) == {100, 200}
    assert set(runs[runs["method"] == "baseline"]["theta"]) == {0.3, 1.0}  # one run, filed under every theta
    prior = runs[runs["method"] == "adherence_dqn_initial_theta_0.9"]
    assert (prior["initial_theta"] == 0.9).all() and (prior["theta"] == 0.3).all()
    assert set(runs[runs["method"].str.endswith("paper_hp")]["zoo_set"]) == {"paper"}

    summary = (tmp_path / "adherence_map_tiny.md").read_text()
    assert "IQM return difference" in summary and "Sample efficiency" in summary
    assert "AdherenceDQN - best rule" in summary and "Rule: constant_left" in summary
    share = summary.split("## The test episodes' share of the uncertainty")[1].split("##")[0]
    assert sum(line.startswith(("| 0.3 ", "| 1 ")) for line in share.splitlines()) == 2 * 3  # 2 thetas x 3 pairs
    for figure in ("heatmap", "sample_efficiency", "profiles", "curves"):
        assert (tmp_path / f"adherence_map_tiny_{figure}.png").stat().st_size > 0


def test_map_rejects_thetas_outside_its_preset(tmp_path):
    command = [sys.executable, "-m", "benchmarks.adherence_map", "--preset", "tiny", "--results-dir", str(tmp_path),
               "--thetas", "0.4"]  # fmt: skip
    result = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert result.returncode == 2 and "--thetas must be among the preset's thetas" in result.stderr
    assert not (tmp_path / "runs").exists()
