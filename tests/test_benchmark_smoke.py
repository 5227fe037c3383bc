"""Every method of the paper-table benchmark runs end to end for a few hundred steps."""

import csv
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_paper_table_smoke_preset_runs_every_method_and_resumes(tmp_path):
    command = [sys.executable, "benchmarks/paper_table.py", "--preset", "smoke", "--results-dir", str(tmp_path)]
    subprocess.run(command, cwd=ROOT, check=True, capture_output=True, timeout=300)
    with open(tmp_path / "paper_table_smoke.csv") as file:
        rows = [row for row in csv.DictReader(file) if row["metric"] == "travel_time"]
    methods = {row["method"] for row in rows}
    assert methods == {"baseline", "regular_dqn", "full_compliance_dqn", "adherence_dqn_oracle", "adherence_dqn"}
    assert all(float(row["mean"]) > 0 for row in rows)
    for name in ("paper_table_smoke.md", "learning_curves_smoke.png", "theta_sweep_smoke.png"):
        assert (tmp_path / name).stat().st_size > 0
    cached = sorted(os.listdir(tmp_path / "runs" / "smoke"))
    assert len(cached) == 5
    # A second call finds every run in the cache and redoes none of them.
    before = {name: os.path.getmtime(tmp_path / "runs" / "smoke" / name) for name in cached}
    subprocess.run(command, cwd=ROOT, check=True, capture_output=True, timeout=300)
    assert before == {name: os.path.getmtime(tmp_path / "runs" / "smoke" / name) for name in cached}
