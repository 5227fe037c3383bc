"""The rl_zoo3 launcher, the Optuna sampler, the tensorboard callback and the shipped zoo configs.

The launcher runs in subprocesses, as a user runs it. Most of them use a small env registered by this module,
which they import through rl_zoo3's ``--gym-packages test_zoo`` (the tests directory goes on PYTHONPATH); the
LaneChange-v0 tests skip when that env cannot be made.
"""

import functools
import glob
import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import optuna
import pandas as pd
import pytest
import yaml
from mdps import agreeing_env
from stable_baselines3 import DQN
from stable_baselines3.common.logger import Logger
from timeouts import BENCHMARK_TIMEOUT_S

from sb3_adherence import AdherenceDQN
from sb3_adherence.callbacks import EpisodeMetricsCallback
from sb3_adherence.hyperparams import convert_adherence_dqn_params, sample_adherence_dqn_params
from sb3_adherence.zoo_config import read_zoo_hyperparameters

TESTS_DIR = Path(__file__).resolve().parent
CONFIGS_DIR = TESTS_DIR.parent / "zoo_configs"
# One state, episodes of ~10 steps: training a few hundred steps takes a second.
SMALL_ENV_ID = "AdherenceAgreeing-v0"
LANE_CHANGE_ID = "LaneChange-v0"
SUBPROCESS_TIMEOUT_S = BENCHMARK_TIMEOUT_S
ALGO_CLASSES = {"adherence_dqn": AdherenceDQN, "dqn": DQN}


def make_small_env(theta: float = 0.5) -> gym.Env:
    """The small env; theta has a default because rl_zoo3's eval env gets no YAML env_kwargs."""
    return agreeing_env(theta)


if SMALL_ENV_ID not in gym.registry:
    gym.register(id=SMALL_ENV_ID, entry_point="test_zoo:make_small_env", max_episode_steps=50)

SMALL_ENV_CONFIG = {
    SMALL_ENV_ID: {
        "n_timesteps": 300,
        "policy": "MlpPolicy",
        "policy_kwargs": "dict(net_arch=[16], activation_fn=nn.ReLU)",
        "buffer_size": 1000,
        "batch_size": 16,
        "learning_starts": 50,
        "train_freq": [1, "episode"],
        "gradient_steps": -1,
        "target_update_interval": 50,
        "exploration_decay": 0.9,
        "env_kwargs": {"theta": 0.5},
        "callback": "sb3_adherence.callbacks.EpisodeMetricsCallback",
    }
}


@functools.cache
def lane_change_problem() -> str | None:
    """Why LaneChange-v0 cannot be made here, or None when it can."""
    try:
        gym.make(LANE_CHANGE_ID).close()
    except Exception as error:  # any failure of the env under construction means: skip its tests
        return f"gym.make({LANE_CHANGE_ID!r}) fails: {type(error).__name__}: {error}"
    return None


def start_zoo(*args: str, unset: tuple[str, ...] = ()) -> subprocess.Popen:
    """Start ``python -m sb3_adherence.zoo *args`` (without the environment variables ``unset``)."""
    pythonpath = os.pathsep.join(filter(None, [str(TESTS_DIR), os.environ.get("PYTHONPATH")]))
    environment = {name: value for name, value in os.environ.items() if name not in unset}
    return subprocess.Popen(
        [sys.executable, "-m", "sb3_adherence.zoo", *args],
        env={**environment, "PYTHONPATH": pythonpath},
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def finish_zoo(process: subprocess.Popen) -> subprocess.CompletedProcess:
    """Wait for a started launcher and fail with its output when it fails."""
    stdout, stderr = process.communicate(timeout=SUBPROCESS_TIMEOUT_S)
    assert process.returncode == 0, f"zoo {process.args[3]} failed:\n{stdout[-3000:]}\n{stderr[-3000:]}"
    return subprocess.CompletedProcess(process.args, process.returncode, stdout, stderr)


def run_zoo(*args: str, unset: tuple[str, ...] = ()) -> subprocess.CompletedProcess:
    """Run ``python -m sb3_adherence.zoo *args`` and fail with its output when it fails."""
    return finish_zoo(start_zoo(*args, unset=unset))


def small_env_args(log_folder: Path) -> list[str]:
    config_path = log_folder / "small.yml"
    config_path.write_text(yaml.safe_dump(SMALL_ENV_CONFIG))
    return [
        "--algo", "adherence_dqn", "--env", SMALL_ENV_ID, "-conf", str(config_path), "-f", str(log_folder),
        "--gym-packages", "test_zoo", "--seed", "0", "--log-interval", "1",
        # One torch thread: much faster than the default on a small, shared CPU.
        "--num-threads", "1",
    ]  # fmt: skip


def latest_saved_model(log_folder: Path, env_id: str) -> Path:
    """The model saved by the latest run (rl_zoo3 saves run N in ``<algo>/<env_id>_N/<env_id>.zip``)."""
    saved = (log_folder / "adherence_dqn").glob(f"{env_id}_*/{env_id}.zip")
    return max(saved, key=lambda path: int(path.parent.name.rsplit("_", 1)[1]))


def tensorboard_scalar_tags(tensorboard_dir: Path) -> set[str]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    tags: set[str] = set()
    for event_file in glob.glob(str(tensorboard_dir / "**" / "events.out.tfevents*"), recursive=True):
        accumulator = EventAccumulator(event_file)
        accumulator.Reload()
        tags.update(accumulator.Tags()["scalars"])
    return tags


@pytest.fixture(scope="module")
def small_env_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    log_folder = tmp_path_factory.mktemp("zoo_small")
    run_zoo("train", *small_env_args(log_folder), "-tb", str(log_folder / "tb"), "--eval-freq", "-1")
    return log_folder


def test_train_saves_a_loadable_model_and_adherence_scalars(small_env_run: Path) -> None:
    model_path = latest_saved_model(small_env_run, SMALL_ENV_ID)
    model = AdherenceDQN.load(model_path)
    assert model.num_timesteps >= 300  # rollouts of whole episodes (train_freq: [1, episode]) overshoot
    assert model.exploration_decay == 0.9  # the YAML's adherence kwargs reached the constructor
    # policy_kwargs reached the model through the launcher's evaluator; the run's config keeps the string as written.
    assert model.policy_kwargs["net_arch"] == [16]
    saved_config = yaml.unsafe_load((model_path.parent / SMALL_ENV_ID / "config.yml").read_text())
    assert dict(saved_config)["policy_kwargs"] == SMALL_ENV_CONFIG[SMALL_ENV_ID]["policy_kwargs"]
    tags = tensorboard_scalar_tags(small_env_run / "tb")
    assert {"adherence/theta_hat", "adherence/compliance_rate", "adherence/disagreement_rate"} <= tags
    # The small env has none of the lane-change metrics: the callback records nothing and does not fail.
    assert not any(tag.startswith("episode/") for tag in tags)


def test_enjoy_runs_the_trained_model(small_env_run: Path) -> None:
    result = run_zoo(
        "enjoy", "--algo", "adherence_dqn", "--env", SMALL_ENV_ID, "-f", str(small_env_run),
        "--gym-packages", "test_zoo", "--no-render", "-n", "50", "--num-threads", "1",
    )  # fmt: skip
    assert "Episode Reward" in result.stdout


def test_optimize_workers_share_a_journal_study_and_its_report(tmp_path: Path) -> None:
    """Two workers started together share one study; the report written last holds both workers' trials.

    Issue 10: workers that end in the same second write the same report file (rl_zoo3 names it by the second);
    this shows that nothing is lost (see the sb3_adherence.zoo docstring).
    """
    storage_path = tmp_path / "study.log"
    study_args = ["--storage", str(storage_path), "--study-name", "s"]
    worker_args = (
        "train", *small_env_args(tmp_path), "-optimize", "--n-trials", "1", "--n-jobs", "1", *study_args,
        "--eval-episodes", "2", "--no-optim-plots",
    )  # fmt: skip
    for worker in [start_zoo(*worker_args) for _ in range(2)]:
        finish_zoo(worker)
    storage = optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(str(storage_path)))
    study = optuna.load_study(study_name="s", storage=storage)
    assert len(study.trials) == 2
    finished = (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.PRUNED)
    assert all(trial.state in finished for trial in study.trials)
    latest_report = max((tmp_path / "adherence_dqn").glob("report_*.csv"), key=lambda path: path.stat().st_mtime)
    assert sorted(pd.read_csv(latest_report)["number"]) == [0, 1]

    # --trial-id retrains with a stored trial's params through the registered converter (rl_zoo3 ignores id 0).
    run_zoo("train", *small_env_args(tmp_path), *study_args, "--trial-id", "1", "--eval-freq", "-1", "-n", "100")
    model = AdherenceDQN.load(latest_saved_model(tmp_path, SMALL_ENV_ID))
    expected = convert_adherence_dqn_params(study.trials[1].params)
    assert model.gamma == pytest.approx(expected["gamma"])
    assert model.batch_size == expected["batch_size"]


@pytest.mark.parametrize("argv", [[], ["bogus"]])
def test_launcher_rejects_a_missing_or_unknown_command(argv: list[str], capsys: pytest.CaptureFixture) -> None:
    from sb3_adherence.zoo import main

    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    assert exit_info.value.code == 2
    assert "usage: python -m sb3_adherence.zoo {train,enjoy,record_video}" in capsys.readouterr().err


def test_sampled_params_are_accepted_by_adherence_dqn() -> None:
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=0))
    schedules_seen = set()
    for _ in range(8):
        trial = study.ask()
        kwargs = sample_adherence_dqn_params(trial, 0, 1, {"using_her_replay_buffer": False, "her_kwargs": {}})
        assert kwargs == convert_adherence_dqn_params(trial.params)
        model = AdherenceDQN("MlpPolicy", agreeing_env(0.5), **kwargs)
        assert model.gamma == kwargs["gamma"]
        assert model.compliance_estimator.forgetting == kwargs["theta_forgetting"]
        schedules_seen.add(trial.params["exploration_schedule"])
        study.tell(trial, 0.0)
    assert schedules_seen == {"linear", "episode_decay"}


def test_sampler_and_converter_agree_whatever_the_number_of_envs() -> None:
    """rl_zoo3 rebuilds a stored trial with the converter alone, so the sampler may add nothing to it."""
    trial = optuna.create_study().ask()
    kwargs = sample_adherence_dqn_params(trial, 0, 4, {})
    assert kwargs == convert_adherence_dqn_params(trial.params)
    assert kwargs["gradient_steps"] == kwargs["train_freq"]


def callback_on_model() -> tuple[EpisodeMetricsCallback, Logger]:
    model = AdherenceDQN("MlpPolicy", agreeing_env(0.5))
    logger = Logger(folder=None, output_formats=[])
    model.set_logger(logger)
    callback = EpisodeMetricsCallback()
    callback.init_callback(model)
    return callback, logger


def test_episode_metrics_callback_averages_final_step_metrics() -> None:
    callback, logger = callback_on_model()
    final_infos = [
        {
            "travel_time": 30.0,
            "average_speed_kmh": 40.0,
            "lane_changes": 2,
            "crashed": False,
            "episode_reward_components": {"speed": -5.0, "safety": -1.0},
        },
        {
            "travel_time": 40.0,
            "average_speed_kmh": 30.0,
            "lane_changes": 4,
            "crashed": True,
            "episode_reward_components": {"speed": -3.0, "safety": 0.0},
        },
    ]
    for final_info in final_infos:
        # The episode-end info counts; the other env's mid-episode info does not.
        callback.update_locals({"dones": np.array([True, False]), "infos": [final_info, {"travel_time": 1000.0}]})
        assert callback.on_step()
    assert logger.name_to_value == pytest.approx(
        {
            "episode/travel_time": 35.0,
            "episode/average_speed_kmh": 35.0,
            "episode/lane_changes": 3.0,
            "episode/crashed": 0.5,
            "episode/reward_speed": -4.0,
            "episode/reward_safety": -0.5,
        }
    )


def test_episode_metrics_callback_skips_absent_keys() -> None:
    callback, logger = callback_on_model()
    callback.update_locals({"dones": np.array([True]), "infos": [{"lane_changes": 1}]})
    assert callback.on_step()
    assert dict(logger.name_to_value) == {"episode/lane_changes": 1.0}


SHIPPED_CONFIGS = sorted(CONFIGS_DIR.glob("*/*.yml"))


@pytest.mark.parametrize(
    "config_path", SHIPPED_CONFIGS, ids=[f"{path.parent.name}/{path.name}" for path in SHIPPED_CONFIGS]
)
def test_shipped_config_builds_its_algorithm(config_path: Path) -> None:
    algo_class = ALGO_CLASSES[config_path.stem]
    for env_id, hyperparams in yaml.safe_load(config_path.read_text()).items():
        assert hyperparams["callback"] == "sb3_adherence.callbacks.EpisodeMetricsCallback"
        # Checked as the launcher checks it: every key an argument of its algorithm or a zoo key, of the right type.
        kwargs, env_kwargs, _ = read_zoo_hyperparameters(str(config_path), env_id, algo_class)
        assert env_kwargs["theta"] == 0.5
        # On the env of its section: a network may read that env's observation (the attention set's does).
        env = gym.make(env_id, **env_kwargs)
        model = algo_class(hyperparams["policy"], env, **kwargs)
        assert model.gamma == hyperparams["gamma"]  # the file's values reach the model
        env.close()


@pytest.fixture
def lane_change_available() -> None:
    problem = lane_change_problem()
    if problem is not None:
        pytest.skip(problem)


@pytest.mark.usefixtures("lane_change_available")
def test_paper_config_trains_and_records_a_video_on_lane_change(tmp_path: Path) -> None:
    config_path = CONFIGS_DIR / "paper" / "adherence_dqn.yml"
    common = ["--algo", "adherence_dqn", "--env", LANE_CHANGE_ID, "-f", str(tmp_path)]
    training = ["-conf", str(config_path), "-n", "300", "--eval-freq", "-1", "--log-interval", "1", "--seed", "0"]
    run_zoo("train", *common, *training, "--num-threads", "1", "-tb", str(tmp_path / "tb"))
    assert AdherenceDQN.load(latest_saved_model(tmp_path, LANE_CHANGE_ID)).exploration_decay == 0.995
    tags = tensorboard_scalar_tags(tmp_path / "tb")
    assert {"adherence/theta_hat", "episode/travel_time", "episode/reward_speed"} <= tags

    # record_video has no --gym-packages: LaneChange-v0 is registered by the launcher's `import sb3_adherence`.
    headless = ("DISPLAY", "WAYLAND_DISPLAY", "XDG_RUNTIME_DIR", "SDL_VIDEODRIVER")
    recording = run_zoo("record_video", *common, "-n", "20", "-o", str(tmp_path / "videos"), unset=headless)
    # Issue 10: SDL's misleading "error: XDG_RUNTIME_DIR is invalid or not set" without a display server.
    assert "XDG_RUNTIME_DIR" not in recording.stdout + recording.stderr
    import imageio.v3 as iio

    (video_path,) = (tmp_path / "videos").glob("*.mp4")
    frames = iio.imread(video_path)
    assert frames.shape[0] >= 20
    assert frames.mean() > 10  # not the black frames of SDL_VIDEODRIVER=dummy


@pytest.mark.parametrize(
    "environment, driver",
    [
        ({}, "offscreen"),
        ({"DISPLAY": ":0"}, None),
        ({"WAYLAND_DISPLAY": "wayland-0"}, None),
        ({"SDL_VIDEODRIVER": "x11"}, "x11"),
    ],
)
def test_offscreen_video_only_without_a_display(environment, driver, monkeypatch: pytest.MonkeyPatch) -> None:
    from sb3_adherence.zoo import use_offscreen_video_without_display

    for name in ("DISPLAY", "WAYLAND_DISPLAY", "SDL_VIDEODRIVER"):
        monkeypatch.setenv(name, "")  # so that monkeypatch restores the variable however the launcher sets it
        monkeypatch.delenv(name)
    for name, value in environment.items():
        monkeypatch.setenv(name, value)
    use_offscreen_video_without_display()
    assert os.environ.get("SDL_VIDEODRIVER") == driver
