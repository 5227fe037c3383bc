"""The dynamic-compliance benchmark runs end to end on its tiny preset: every (driver, method, seed) and its reports."""

import os
import subprocess
import sys

import pandas as pd
from timeouts import BENCHMARK_TIMEOUT_S

from benchmarks.runner.specs import RULE_METHODS

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_tiny_benchmark_runs_every_driver_method_and_seed(tmp_path):
    command = [sys.executable, "-m", "benchmarks.dynamic_compliance", "--preset", "tiny",
               "--results-dir", str(tmp_path), "--bootstrap-reps", "100"]  # fmt: skip
    result = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=BENCHMARK_TIMEOUT_S)
    assert result.returncode == 0, result.stderr[-3000:]
    assert f"full benchmark ({46 + 3 * len(RULE_METHODS)} runs)" in result.stdout

    runs = pd.read_csv(tmp_path / "dynamic_compliance_tiny_runs.csv")
    assert {"driver", "method", "seed", "split", "return", "travel_time", "commit", "command", "machine"} <= set(
        runs.columns
    )
    test = runs[runs["split"] == "test"]
    trained = {(d, m, s) for d in ("contextual", "drift", "constant")
               for m in ("regular_dqn", "adherence_dqn", "adherence_dqn_contextual") for s in (200, 201)}  # fmt: skip
    baseline = {(d, "baseline", 0) for d in ("contextual", "drift", "constant")}  # one run, filed under every driver
    rules = {(d, rule, 0) for d in ("contextual", "drift", "constant") for rule in RULE_METHODS}  # one run per driver
    assert set(zip(test["driver"], test["method"], test["seed"], strict=True)) == trained | baseline | rules
    assert not test.duplicated(["driver", "method", "seed"]).any()
    # Only the contextual model is checked against the env's theta(x, u), and it is a mean absolute error.
    errors = test.groupby("method")["compliance_calibration_error"]
    assert errors.apply(lambda e: e.notna().all())["adherence_dqn_contextual"]
    assert errors.apply(lambda e: e.isna().all())[["regular_dqn", "adherence_dqn", "baseline", *RULE_METHODS]].all()
    assert test["compliance_calibration_error"].dropna().between(0, 1).all()

    summary = (tmp_path / "dynamic_compliance_tiny.md").read_text()
    for driver in ("contextual", "drift", "constant"):
        assert f"## Driver `{driver}`" in summary
    assert "IQM return difference" in summary and "mean |theta_hat - theta|" in summary
    assert summary.count("AdherenceDQN (contextual theta) - best rule") == 3
    assert "| Rule: constant_left | 1 |" in summary
    # Each driver has its own cached runs; the trained ones with their models.
    assert len(os.listdir(tmp_path / "runs" / "dynamic_compliance_tiny")) == 1 + 2 * 3 * 3 * 2 + 3 * len(RULE_METHODS)
