"""Zoo hyperparameter files: nonsense is refused with the file, the key and what to write; expressions run no code.

Issue 20: an empty file or ``learning_rate: fast`` gave rl_zoo3's raw tracebacks, and ``policy_kwargs`` strings went
to ``eval`` with builtins reachable (``__import__("os").system(...)`` ran), through ``read_zoo_hyperparameters``
and through ``python -m sb3_adherence.zoo train``.
"""

import os
import subprocess
import sys
from pathlib import Path

import pytest
import rl_zoo3
import rl_zoo3.exp_manager
import yaml
from rl_zoo3.utils import ALGOS
from stable_baselines3 import DQN

from sb3_adherence import AdherenceDQN
from sb3_adherence.zoo_config import (
    EXPRESSION_KEYS,
    ZooConfigError,
    check_zoo_hyperparameters,
    evaluate_zoo_expression,
    read_zoo_hyperparameters,
)

REPOSITORY = Path(__file__).resolve().parent.parent
PAPER_CONFIG = REPOSITORY / "zoo_configs" / "paper" / "adherence_dqn.yml"
ENV_ID = "LaneChange-v0"
RL_ZOO3_FILES = sorted((Path(rl_zoo3.__file__).parent / "hyperparams").glob("*.yml"))
LAUNCHER_TIMEOUT_S = 300


def rl_zoo3_entries() -> list[tuple[str, str, dict]]:
    """(algorithm name, env id, entry) of every entry of rl_zoo3's shipped hyperparameter files."""
    return [
        (path.stem, env_id, entry)
        for path in RL_ZOO3_FILES
        for env_id, entry in yaml.safe_load(path.read_text()).items()
    ]


def test_every_expression_of_rl_zoo3s_files_reads_as_rl_zoo3_evaluates_it() -> None:
    expressions = {
        " ".join(entry[key].split())
        for _, _, entry in rl_zoo3_entries()
        for key in EXPRESSION_KEYS
        if isinstance(entry.get(key), str)
    }
    assert len(expressions) > 40  # policy_kwargs with nn.ReLU and nn.GELU, normalize dicts, HER buffers, ...
    for text in sorted(expressions):
        # rl_zoo3 evaluates these strings in its exp_manager module's namespace (trusted, shipped text).
        assert evaluate_zoo_expression(text, "rl_zoo3") == eval(text, vars(rl_zoo3.exp_manager)), text


def test_the_checks_accept_every_entry_of_rl_zoo3s_files() -> None:
    refused = {}
    for algo, env_id, entry in rl_zoo3_entries():
        if algo in ALGOS:  # her.yml is for an algorithm rl_zoo3 no longer registers
            try:
                check_zoo_hyperparameters(entry, f"{algo}.yml ({env_id})", ALGOS[algo])
            except ZooConfigError as error:
                refused[f"{algo}/{env_id}"] = str(error)
    # Wrappers of packages not installed here (minigrid, ae) or gone (gymnasium.wrappers.time_limit): rl_zoo3 cannot
    # import them either.
    assert refused and all("env_wrapper: cannot import" in message for message in refused.values()), refused


@pytest.mark.parametrize(
    "text, refused",
    [
        ('__import__("os").system("touch {marker}")', "a call of __import__('os').system"),
        ('dict(a=__import__("os").system("touch {marker}"))', "a call of __import__('os').system"),
        ("().__class__.__bases__[0].__subclasses__()", "a call of ().__class__.__bases__[0].__subclasses__"),
        ("nn.ReLU.__init__.__globals__", "'nn.ReLU.__init__.__globals__'"),
        ("dict.__subclasses__", "'dict.__subclasses__'"),
        ('open("{marker}", "w")', "a call of open"),
        ("nn.Module", "'nn.Module'"),
        ("os", "'os'"),
        ("dict(**{{}})", "a call of dict"),
        ("lambda: 0", "'lambda: 0'"),
        ("[1] * 3", "'[1] * 3'"),
    ],
)
def test_expressions_beyond_literals_dict_and_activations_are_refused(text: str, refused: str, tmp_path: Path) -> None:
    marker = tmp_path / "ran"
    with pytest.raises(ZooConfigError) as error:
        evaluate_zoo_expression(text.format(marker=marker), "my.yml: policy_kwargs")
    assert str(error.value).startswith(f"my.yml: policy_kwargs: {refused} is not allowed")
    assert 'e.g. policy_kwargs: "dict(net_arch=[64, 64], activation_fn=nn.ReLU)"' in str(error.value)
    assert not marker.exists()


def test_an_expression_that_is_not_python_is_refused() -> None:
    with pytest.raises(ZooConfigError, match=r"^my.yml: policy_kwargs: 'dict\(' is not a Python expression"):
        evaluate_zoo_expression("dict(", "my.yml: policy_kwargs")


def paper_entry() -> dict:
    return yaml.safe_load(PAPER_CONFIG.read_text())[ENV_ID]


def write_entry(tmp_path: Path, **changes: object) -> Path:
    """The paper's adherence_dqn.yml with ``changes`` (a value None removes the key)."""
    entry = {**paper_entry(), **changes}
    path = tmp_path / "changed.yml"
    path.write_text(yaml.safe_dump({ENV_ID: {key: value for key, value in entry.items() if value is not None}}))
    return path


# (changes to the paper's file, the start of the error message after "<file> (LaneChange-v0): ")
BAD_ENTRIES = [
    ({"learning_rate": "fast"}, "learning_rate is 'fast': write a number (PyYAML reads 1e-4 without a dot"),
    ({"learning_rate": "lin_fast"}, "learning_rate is 'lin_fast': write a number"),
    ({"gamma": "9.5e-1"}, "gamma is '9.5e-1': write a number (PyYAML reads 1e-4 without a dot as a string"),
    ({"batch_size": True}, "batch_size is True: write a number"),
    (
        {"optimize_memory_usage": "no"},
        "optimize_memory_usage is 'no': write true or false (a YAML bool, without quotes).",
    ),
    ({"optimize_memory_usage": 0}, "optimize_memory_usage is 0: write true or false"),
    ({"n_timesteps": None}, "n_timesteps is None: write a positive number"),
    ({"n_timesteps": "1e5"}, "n_timesteps is '1e5': write a positive number"),
    ({"lerning_rate": 0.001}, "lerning_rate is not an argument of AdherenceDQN nor a zoo key: remove it or fix"),
    ({"seed": 3}, "seed is set on the command line (rl_zoo3's --seed): remove it from the file."),
    ({"policy_kwargs": "dict(net_arch=[8], activation_fn=nn.Relu)"}, "policy_kwargs: 'nn.Relu' is not allowed"),
    ({"callback": "subprocess.Popen"}, "callback: 'subprocess.Popen' is not a stable_baselines3.common.callbacks."),
    ({"callback": "sb3_adherence.callbacks.Nope"}, "callback: cannot import 'sb3_adherence.callbacks.Nope'"),
    ({"env_wrapper": [{"os.system": {"command": "true"}}]}, "env_wrapper: 'os.system' is not a gymnasium.core.Wrapper"),
    ({"policy": "stable_baselines3.DQN"}, "policy: 'stable_baselines3.DQN' is not a stable_baselines3.common.policies"),
]


@pytest.mark.parametrize("changes, message", BAD_ENTRIES, ids=[next(iter(changes)) for changes, _ in BAD_ENTRIES])
def test_read_zoo_hyperparameters_names_the_file_the_key_and_what_to_write(
    changes: dict, message: str, tmp_path: Path
) -> None:
    path = write_entry(tmp_path, **changes)
    with pytest.raises(ZooConfigError) as error:
        read_zoo_hyperparameters(str(path), ENV_ID)
    assert str(error.value).startswith(f"{path} ({ENV_ID}): {message}")


def test_an_argument_of_another_algorithm_is_refused() -> None:
    with pytest.raises(ZooConfigError, match="baseline_target is not an argument of DQN nor a zoo key"):
        read_zoo_hyperparameters(str(PAPER_CONFIG), ENV_ID, DQN)


@pytest.mark.parametrize(
    "text, message",
    [
        ("", "is empty: write one entry of hyperparameters per env id, e.g.\nLaneChange-v0:\n  n_timesteps:"),
        ("# nothing yet\n", "is empty"),
        ("- 1\n- 2\n", "must map each env id to a mapping of hyperparameters"),
        ("LaneChange-v0: fast\n", "must map each env id to a mapping of hyperparameters"),
        ("LaneChange-v0: {n_timesteps: 1\n", "is not valid YAML"),
        ("CartPole-v1: {n_timesteps: 100}\n", "has no entry for 'LaneChange-v0' (it has ['CartPole-v1']): add one."),
    ],
)
def test_a_file_that_is_not_a_mapping_of_entries_is_refused(text: str, message: str, tmp_path: Path) -> None:
    path = tmp_path / "file.yml"
    path.write_text(text)
    with pytest.raises(ZooConfigError) as error:
        read_zoo_hyperparameters(str(path), ENV_ID)
    assert str(error.value).startswith(f"{path} {message}")


def test_a_missing_file_is_refused_with_what_to_pass(tmp_path: Path) -> None:
    with pytest.raises(ZooConfigError, match="No hyperparameter file .*: run from the repository root or pass"):
        read_zoo_hyperparameters(str(tmp_path / "missing.yml"), ENV_ID)


def test_the_shipped_expression_reads_to_the_paper_network() -> None:
    kwargs, env_kwargs, n_timesteps = read_zoo_hyperparameters(str(PAPER_CONFIG), ENV_ID, AdherenceDQN)
    assert kwargs["policy_kwargs"] == {"net_arch": [128], "activation_fn": __import__("torch").nn.ReLU}
    assert kwargs["train_freq"] == (1, "episode") and n_timesteps == 120_000 and env_kwargs["theta"] == 0.5


def run_launcher_train(config_path: Path, log_folder: Path, *extra: str) -> subprocess.CompletedProcess:
    # The errors come before any env is made: no --gym-packages, no training.
    return subprocess.run(
        [
            sys.executable, "-m", "sb3_adherence.zoo", "train", "--algo", "adherence_dqn", "--env", ENV_ID,
            "-conf", str(config_path), "-f", str(log_folder), "-n", "10", *extra,
        ],
        capture_output=True, text=True, timeout=LAUNCHER_TIMEOUT_S, cwd=REPOSITORY,
        env={**os.environ, "PYTHONWARNINGS": "ignore"},
    )  # fmt: skip


LAUNCHER_CASES = {
    "empty": ("", "is empty: write one entry of hyperparameters per env id"),
    "learning_rate": ({"learning_rate": "fast"}, f"(hyperparameters for {ENV_ID}): learning_rate is 'fast': write"),
    "optimize_memory_usage": (
        {"optimize_memory_usage": "no"},
        f"(hyperparameters for {ENV_ID}): optimize_memory_usage is 'no': write true or false",
    ),
    "policy_kwargs": (
        {"policy_kwargs": '__import__("os").system("touch {marker}")'},
        f"(hyperparameters for {ENV_ID}): policy_kwargs: a call of __import__('os').system is not allowed",
    ),
    "callback": (
        {"callback": {"subprocess.Popen": {"args": ["touch", "{marker}"]}}},
        f"(hyperparameters for {ENV_ID}): callback: 'subprocess.Popen' is not a",
    ),
}


@pytest.mark.parametrize("case", list(LAUNCHER_CASES))
def test_the_launcher_stops_on_a_bad_file_with_one_error_and_runs_nothing(case: str, tmp_path: Path) -> None:
    changes, message = LAUNCHER_CASES[case]
    marker = tmp_path / "ran"
    if isinstance(changes, str):
        path = tmp_path / "changed.yml"
        path.write_text(changes)
    else:
        path = write_entry(tmp_path, **yaml.safe_load(yaml.safe_dump(changes).replace("{marker}", str(marker))))
    result = run_launcher_train(path, tmp_path / "logs")
    assert result.returncode == 2, result.stderr[-3000:]
    assert f"python -m sb3_adherence.zoo train: error: {path} {message}" in result.stderr
    assert "Traceback" not in result.stderr
    assert not marker.exists()


def test_the_launcher_names_command_line_overrides(tmp_path: Path) -> None:
    result = run_launcher_train(PAPER_CONFIG, tmp_path / "logs", "--hyperparams", "optimize_memory_usage:'no'")
    assert result.returncode == 2, result.stderr[-3000:]
    where = f"(hyperparameters for {ENV_ID}, with --hyperparams optimize_memory_usage)"
    assert f"{where}: optimize_memory_usage is 'no'" in result.stderr
