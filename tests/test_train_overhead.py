"""benchmarks.train_overhead (issue 10) and learn_speed (issue 25) run; the committed results only when asked."""

import subprocess
import sys
from pathlib import Path

from timeouts import BENCHMARK_TIMEOUT_S

ROOT = Path(__file__).resolve().parent.parent
COMMITTED = ROOT / "benchmarks" / "results" / "train_overhead.md"


def test_a_short_run_prints_both_measurements_and_leaves_the_committed_results_alone():
    before = COMMITTED.read_bytes()
    command = [sys.executable, "-m", "benchmarks.train_overhead", "--rounds", "1", "--block", "5"]
    command += ["--transitions", "500", "--learn-rounds", "1", "--learn-block", "50", "--learning-starts", "50"]
    result = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=BENCHMARK_TIMEOUT_S, check=True)
    assert "## train(), per gradient step" in result.stdout and "## learn(), per env step" in result.stdout
    assert "- commit: `" in result.stdout
    assert COMMITTED.read_bytes() == before


def test_learn_speed_measures_the_limit_the_learner_and_the_toy_in_one_short_run():
    command = [sys.executable, "-m", "benchmarks.learn_speed", "--rounds", "1", "--block", "20", "--n-envs", "2"]
    command += ["--optimizer-kwargs", "foreach", "--toy-rounds", "1", "--toy-block", "50"]
    command += ["--toy-learning-starts", "50", "--warm-up", "10"]
    result = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=BENCHMARK_TIMEOUT_S, check=True)
    for row in ("bare step, default Adam", "bare step, foreach Adam", "AdherenceDQN.learn, one env, default Adam",
                "AdherenceDQN.learn, one env, foreach Adam", "AdherenceDQN.learn, 2 envs, default Adam"):
        assert f"| {row} |" in result.stdout
    assert "## A fast toy: AdherenceDQN.learn against DQN.learn" in result.stdout and "- commit: `" in result.stdout
