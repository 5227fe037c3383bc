"""benchmarks.train_overhead runs, and writes to the committed results only when asked (issue 10)."""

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
