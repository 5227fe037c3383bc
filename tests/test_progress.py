"""The demo's progress line (issue 10: `make demo` printed nothing for 80-150 s of training)."""

import io

import pytest
from mdps import shortcut_env
from stable_baselines3 import DQN
from stable_baselines3.common.env_util import make_vec_env

from sb3_adherence import AdherenceDQN
from sb3_adherence.callbacks import ProgressLineCallback

pytestmark = pytest.mark.usefixtures("one_torch_thread")

SMALL = {"learning_starts": 20, "policy_kwargs": {"net_arch": [8]}, "buffer_size": 500, "seed": 0}


def test_one_line_per_tenth_of_the_run_with_time_return_and_theta_hat():
    output = io.StringIO()
    AdherenceDQN("MlpPolicy", shortcut_env(0.5), **SMALL).learn(200, callback=ProgressLineCallback(file=output))
    lines = output.getvalue().splitlines()
    assert [line.split(" steps")[0].strip() for line in lines] == [f"{step}/200" for step in range(20, 201, 20)]
    assert lines[-1].startswith("200/200 steps (100%) | ")
    assert " s left | episode return " in lines[-1] and "| theta_hat 0." in lines[-1]


def test_continued_runs_vectorized_envs_and_any_sb3_algorithm():
    output = io.StringIO()
    model = DQN("MlpPolicy", make_vec_env(lambda: shortcut_env(0.5), n_envs=3), **SMALL)
    model.learn(90, callback=ProgressLineCallback(n_lines=4, file=output))
    first_end = model.num_timesteps  # SB3 finishes the last rollout (train_freq 4 x 3 envs): 96
    model.learn(30, callback=ProgressLineCallback(n_lines=2, file=output), reset_num_timesteps=False)
    steps = [line.split(" steps")[0].strip() for line in output.getvalue().splitlines()]
    # Steps come in threes: a line at the first step past each quarter, none twice; the second run counts on.
    end = first_end + 30
    assert steps == ["24/90", "45/90", "69/90", "90/90", f"{first_end + 15}/{end}", f"{end}/{end}"]
    assert "theta_hat" not in output.getvalue()
    with pytest.raises(ValueError, match="n_lines"):
        ProgressLineCallback(n_lines=0)


def test_demo_prints_progress_and_a_tensorboard_command_that_exists(tmp_path, capsys):
    """Issue 10: `make demo` printed nothing while training, and a `tensorboard` that was not on PATH."""
    from sb3_adherence import demo

    arguments = ["--timesteps", "300", "--test-episodes", "1", "--save", str(tmp_path / "model.zip")]
    with pytest.warns(UserWarning, match="no gradient step"):  # 300 steps <= learning_starts of the tuned config
        demo.main([*arguments, "--tensorboard-log", str(tmp_path / "tb")])
    output = capsys.readouterr().out
    progress = [line for line in output.splitlines() if " steps (" in line]
    assert [line.split(" steps")[0].strip() for line in progress] == [f"{step}/300" for step in range(30, 301, 30)]
    assert "Evaluating on 1 seeded test episodes" in output
    assert f"Tensorboard logs: .venv/bin/tensorboard --logdir {tmp_path / 'tb'}" in output
