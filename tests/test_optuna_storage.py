"""Tuning with rl_zoo3's -optimize: two worker processes share one Optuna study in an RDB (sqlite) storage."""

import os
import subprocess
import sys

import optuna
from test_zoo import SUBPROCESS_TIMEOUT_S, TESTS_DIR, small_env_args


def test_two_optimize_workers_share_a_sqlite_study(tmp_path):
    storage = f"sqlite:///{tmp_path / 'study.db'}"
    # The study must exist before two processes race to create it (as a user would: optuna create-study).
    optuna.create_study(study_name="shared", storage=storage, direction="maximize")
    pythonpath = os.pathsep.join(filter(None, [str(TESTS_DIR), os.environ.get("PYTHONPATH")]))
    workers = []
    for worker in range(2):
        log_folder = tmp_path / f"worker{worker}"  # own log folder: the zoo numbers its runs per folder
        log_folder.mkdir()
        command = [sys.executable, "-m", "sb3_adherence.zoo", "train", *small_env_args(log_folder), "-optimize",
                   "--n-trials", "2", "--n-jobs", "1", "--storage", storage, "--study-name", "shared",
                   "--eval-episodes", "2", "--no-optim-plots", "-n", "200"]  # fmt: skip
        workers.append(
            subprocess.Popen(command, env={**os.environ, "PYTHONPATH": pythonpath}, stdout=subprocess.PIPE,
                             stderr=subprocess.STDOUT, text=True)  # fmt: skip
        )
    for process in workers:
        output, _ = process.communicate(timeout=SUBPROCESS_TIMEOUT_S)
        assert process.returncode == 0, output[-3000:]

    study = optuna.load_study(study_name="shared", storage=storage)
    assert len(study.trials) == 4  # 2 trials from each worker, in the one study
    finished = (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.PRUNED)
    assert all(trial.state in finished for trial in study.trials)
    assert len({trial.number for trial in study.trials}) == 4
