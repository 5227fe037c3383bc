"""The structural-edge benchmark (a new driver, recorded drives) runs every stage on its tiny preset."""

import os
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pandas as pd
import pytest
from timeouts import BENCHMARK_TIMEOUT_S

import sb3_adherence  # noqa: F401  (registers LaneChange-v0)
from benchmarks.runner.specs import RULE_METHODS
from benchmarks.structural_edge.stages import UNSUPPORTED_PROBABILITY, SupportCheck

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def run_tiny(results_dir):
    command = [sys.executable, "-m", "benchmarks.structural_edge", "--preset", "tiny",
               "--results-dir", str(results_dir), "--bootstrap-reps", "100"]  # fmt: skip
    result = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=BENCHMARK_TIMEOUT_S)
    assert result.returncode == 0, result.stderr[-3000:]
    return result


def test_tiny_preset_runs_every_stage_writes_the_tables_and_resumes(tmp_path):
    run_tiny(tmp_path)
    transfer = pd.read_csv(tmp_path / "transfer_runs_tiny.csv")
    offline = pd.read_csv(tmp_path / "offline_runs_tiny.csv")
    for table in (transfer, offline):
        assert {"method", "seed", "timesteps", "split", "return", "travel_time", "theta", "commit", "command",
                "machine"} <= set(table.columns)  # fmt: skip
    assert "pretrain_theta" in transfer.columns
    assert not transfer.duplicated(["theta", "method", "seed", "timesteps", "split"]).any()
    offline_keys = ["method", "seed", "timesteps", "split", "conservative_weight", "gradient_steps"]
    assert not offline.duplicated(offline_keys).any()

    test = transfer[transfer["split"] == "test"]
    moved = test[test["method"].str.endswith("_transfer")]
    # Each pretrained model meets the new driver zero-shot (0 steps) and after fine-tuning, for both methods.
    assert set(zip(moved["method"], moved["timesteps"], strict=True)) == {
        (m, t) for m in ("regular_dqn_transfer", "adherence_dqn_transfer") for t in (0, 200)
    }
    assert (moved["theta"] == 0.2).all() and (moved["pretrain_theta"] == 0.5).all()
    # From scratch at the new theta and at the pretraining theta (the pretraining run itself).
    scratch = test[test["method"].isin(["regular_dqn", "adherence_dqn"])]
    assert set(scratch["theta"]) == {0.2, 0.5} and len(scratch) == 2 * 2 * 2
    # AdherenceDQN re-estimates theta on the new driver, from its prior.
    estimates = moved[moved["method"] == "adherence_dqn_transfer"]
    assert estimates["initial_theta"].eq(0.5).all() and estimates["theta_hat"].between(0, 1).all()

    models = offline[offline["method"] == "adherence_dqn_offline"]
    assert set(models["conservative_weight"]) == {0.0, 1.0}
    # Offline: no env interaction; the curve is over gradient steps.
    assert (models["timesteps"] == 0).all() and set(models["gradient_steps"]) == {50, 100}
    assert models["unsupported_recommendations"].between(0, 1).all()
    tuned = offline[offline["method"] == "adherence_dqn_offline_finetuned"]
    assert len(tuned[tuned["split"] == "test"]) == 2 and tuned["conservative_weight"].nunique() == 1

    summary = (tmp_path / "structural_edge_tiny.md").read_text()
    assert "New driver theta = 0.2" in summary and "(chosen)" in summary
    assert "AdherenceDQN - best rule that needs no learning" in summary
    assert set(transfer[transfer["method"].isin(RULE_METHODS)]["theta"]) == {0.2, 0.5}
    assert (tmp_path / "structural_edge_tiny.png").stat().st_size > 0
    cached = sorted(os.listdir(tmp_path / "runs" / "structural_edge_tiny"))
    # baseline, transfer + scratch, offline, fine-tuned, each rule at the new theta and at 0.5; the runs from
    # scratch (two learners, two seeds) keep their models beside them
    assert len(cached) == 1 + 2 * (2 + 2) + 2 * 2 + 2 + 2 * len(RULE_METHODS) + 2 * 2
    assert {name for name in cached if name.endswith(".zip")} == {
        f"{method}_theta0.2_seed{seed}.zip" for method in ("regular_dqn", "adherence_dqn") for seed in (0, 1)}
    before = {name: os.path.getmtime(tmp_path / "runs" / "structural_edge_tiny" / name) for name in cached}
    run_tiny(tmp_path)
    assert before == {name: os.path.getmtime(tmp_path / "runs" / "structural_edge_tiny" / name) for name in cached}


def test_support_check_scores_recommendations_against_the_drivers_own_distribution():
    env = SupportCheck(gym.make("LaneChange-v0", theta=0.0))
    _, info = env.reset(seed=5)
    probs = np.asarray(info["baseline_probs"])
    action = int(np.argmin(probs))
    env.step(action)
    assert env.unsupported == float(probs[action] < UNSUPPORTED_PROBABILITY)
    with pytest.raises(KeyError, match="baseline_probs"):
        SupportCheck(gym.make("CartPole-v1")).reset(seed=0)
