"""The study file: a YAML description of a study, checked key by key (:class:`StudySpec`).

A study is a list of blocks; each block is a list of episodes (their seeds) driven with one kind of advice:
none (the driver alone), a rule that needs no learning
(``sb3_adherence.envs.lane_change.recommenders.RULES``), or a saved model. The block order is drawn per
participant from a recorded seed when ``randomize_block_order`` is true.
Every key has a default except ``blocks``; an unknown or bad key is an error that names it and says what to write.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import yaml

from sb3_adherence.envs.lane_change.config import LaneChangeConfig
from sb3_adherence.envs.lane_change.human import COMPLIANCE_KEYS

#: What identifies a study, a block or a participant: letters, digits, ``_`` and ``-`` (never a file name).
CODE_PATTERN = re.compile(r"^[A-Za-z0-9_-]{1,64}$")
MAX_EPISODES_PER_BLOCK = 1000

DEFAULT_CONSENT = (
    "This is a driving study. You drive a simulated car with the keyboard, sometimes with advice. We record your "
    "participant code and what you do (keys and reaction times), nothing else. You may stop at any time."
)
DEFAULT_INSTRUCTIONS = (
    "You drive the green car. Press the left arrow to change to the left lane, the up arrow to keep your lane and "
    "the right arrow to change to the right lane. Go straight on at the end of the road, fast and safely."
)


class StudySpecError(ValueError):
    """A study file is malformed; the message names the key."""


@dataclass(frozen=True)
class Advice:
    """What recommends during a block: ``kind`` ``"none"``, ``"rule"`` (``name`` in RULES) or ``"model"`` (``path``).

    :param kind: "none", "rule" or "model"
    :param name: the rule's name (kind "rule")
    :param path: the model zip, absolute (kind "model"; relative paths in the file are read from its folder)
    :param algorithm: the class that loads the model: "AdherenceDQN", "ContextualAdherenceDQN" or "DQN"
    """

    kind: str
    name: str | None = None
    path: Path | None = None
    algorithm: str = "AdherenceDQN"

    @property
    def condition(self) -> str:
        """The condition as the logs name it: ``none``, ``rule:<name>`` or ``model:<file name>``."""
        if self.kind == "rule":
            return f"rule:{self.name}"
        if self.kind == "model":
            return f"model:{self.path.name}"
        return "none"


@dataclass(frozen=True)
class Block:
    """One block of a study: episodes with one kind of advice.

    :param name: the block's name (a code)
    :param advice: what recommends
    :param seeds: the episodes' reset seeds, in the order they are driven
    """

    name: str
    advice: Advice
    seeds: tuple[int, ...]


@dataclass(frozen=True)
class Pace:
    """How fast a decision goes by.

    :param decision_seconds: wall-clock seconds per decision (default: the env's decision period, real time)
    :param advance_on_key: step as soon as a key is pressed instead of at the end of the interval (self-paced)
    """

    decision_seconds: float
    advance_on_key: bool = False


@dataclass(frozen=True)
class StudySpec:
    """A checked study file.

    :param study: the study's code (in every log row)
    :param consent: the consent screen's text
    :param instructions: the instructions shown before the first block
    :param env: LaneChange-v0 config overrides (without the human's keys: the person is the human)
    :param blocks: the blocks, in the file's order
    :param randomize_block_order: draw the block order per participant (from a seed recorded in the log)
    :param pace: the pace of decisions
    """

    study: str
    consent: str
    instructions: str
    env: LaneChangeConfig
    blocks: tuple[Block, ...]
    randomize_block_order: bool
    pace: Pace

    @classmethod
    def load(cls, path: str | Path) -> StudySpec:
        """Read and check a study file.

        :param path: the YAML file
        :return: the study
        :raises StudySpecError: naming the bad key
        """
        path = Path(path)
        if not path.is_file():
            raise StudySpecError(f"No study file {str(path)!r}: pass --study with the path of a YAML study file.")
        try:
            data = yaml.safe_load(path.read_text(encoding="utf-8"))
        except yaml.YAMLError as error:
            raise StudySpecError(f"{path} is not valid YAML: {error}") from error
        return cls.from_dict(data, base_dir=path.resolve().parent, where=str(path))

    @classmethod
    def example(cls) -> StudySpec:
        """The built-in example study (``--example``): a short block alone and one with a shipped rule's advice."""
        text = resources.files("sb3_adherence.study").joinpath("example_study.yml").read_text(encoding="utf-8")
        return cls.from_dict(yaml.safe_load(text), base_dir=Path.cwd(), where="the example study")

    @classmethod
    def from_dict(cls, data: Any, base_dir: Path, where: str = "the study file") -> StudySpec:
        """A study from the parsed YAML.

        :param data: the mapping the file holds
        :param base_dir: where relative model paths are read from
        :param where: how to name the file in errors
        :return: the study
        :raises StudySpecError: naming the bad key
        """
        data = _mapping(data, where)
        _known(data, ("study", "consent", "instructions", "env", "blocks", "randomize_block_order", "pace"), where)
        env = _env_config(data.get("env", {}), where)
        blocks_data = data.get("blocks")
        if not isinstance(blocks_data, list) or not blocks_data:
            raise StudySpecError(f"{where}: key 'blocks' must be a non-empty list of blocks, got {blocks_data!r}.")
        blocks = tuple(_block(entry, f"{where}: blocks[{i}]", base_dir) for i, entry in enumerate(blocks_data))
        names = [block.name for block in blocks]
        if len(set(names)) != len(names):
            raise StudySpecError(f"{where}: the block names {names} must differ (they name the blocks in the logs).")
        randomize = data.get("randomize_block_order", True)
        if not isinstance(randomize, bool):
            raise StudySpecError(f"{where}: key 'randomize_block_order' must be true or false, got {randomize!r}.")
        return cls(
            study=_code(data.get("study", "study"), f"{where}: key 'study'"),
            consent=_text(data.get("consent", DEFAULT_CONSENT), f"{where}: key 'consent'"),
            instructions=_text(data.get("instructions", DEFAULT_INSTRUCTIONS), f"{where}: key 'instructions'"),
            env=env,
            blocks=blocks,
            randomize_block_order=randomize,
            pace=_pace(data.get("pace", {}), env, f"{where}: key 'pace'"),
        )


def _mapping(value: Any, where: str) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        raise StudySpecError(f"{where} must be a mapping of keys to values, got {type(value).__name__}.")
    return value


def _known(data: Mapping[str, Any], keys: tuple[str, ...], where: str) -> None:
    unknown = sorted(str(key) for key in data if key not in keys)
    if unknown:
        raise StudySpecError(f"{where}: unknown key(s) {unknown}; the keys are {list(keys)}.")


def _code(value: Any, where: str) -> str:
    if not isinstance(value, str) or not CODE_PATTERN.match(value):
        raise StudySpecError(f"{where} must be 1-64 letters, digits, '_' or '-', got {value!r}.")
    return value


def _text(value: Any, where: str) -> str:
    if not isinstance(value, str) or not value.strip():
        raise StudySpecError(f"{where} must be a non-empty text, got {value!r}.")
    return value.strip()


def _env_config(value: Any, where: str) -> LaneChangeConfig:
    overrides = dict(_mapping(value, f"{where}: key 'env'"))
    # The person is the human: the env's own simulated human (theta 1) executes what it is told.
    human = sorted(set(overrides) & set(COMPLIANCE_KEYS))
    if human:
        raise StudySpecError(
            f"{where}: env key(s) {human} set the simulated human's compliance, but in a study the person is the "
            "human: remove them."
        )
    try:
        # theta 1: the env's own human executes exactly the action it is given, the person's.
        return LaneChangeConfig.from_dict({**overrides, "theta": 1.0, "compliance": "constant"})
    except ValueError as error:
        raise StudySpecError(f"{where}: key 'env': {error}") from error


def _block(value: Any, where: str, base_dir: Path) -> Block:
    data = _mapping(value, where)
    _known(data, ("name", "advice", "seeds", "episodes", "first_seed"), where)
    name = _code(data.get("name"), f"{where}: key 'name'")
    if "seeds" in data and ("episodes" in data or "first_seed" in data):
        raise StudySpecError(f"{where}: give either 'seeds' (a list) or 'episodes' and 'first_seed', not both.")
    if "seeds" in data:
        seeds = data["seeds"]
        if not isinstance(seeds, list) or not seeds or not all(_is_seed(seed) for seed in seeds):
            raise StudySpecError(f"{where}: key 'seeds' must be a non-empty list of integers >= 0, got {seeds!r}.")
    else:
        episodes, first = data.get("episodes"), data.get("first_seed", 0)
        if not _is_seed(episodes) or not 1 <= episodes <= MAX_EPISODES_PER_BLOCK:
            raise StudySpecError(
                f"{where}: key 'episodes' must be an integer in 1..{MAX_EPISODES_PER_BLOCK}, got {episodes!r} "
                "(or give 'seeds', a list)."
            )
        if not _is_seed(first):
            raise StudySpecError(f"{where}: key 'first_seed' must be an integer >= 0, got {first!r}.")
        seeds = list(range(first, first + episodes))
    return Block(name, _advice(data.get("advice", "none"), f"{where}: key 'advice'", base_dir), tuple(seeds))


def _is_seed(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= 0


ALGORITHMS = ("AdherenceDQN", "ContextualAdherenceDQN", "DQN")


def _advice(value: Any, where: str, base_dir: Path) -> Advice:
    if value == "none" or value is None:
        return Advice("none")
    data = _mapping(value, where)
    _known(data, ("rule", "model", "algorithm"), where)
    if ("rule" in data) == ("model" in data):
        raise StudySpecError(
            f"{where} must be 'none', {{rule: NAME}} or {{model: PATH, algorithm: AdherenceDQN}}, got {value!r}."
        )
    if "rule" in data:
        from sb3_adherence.study.recommenders import rule_names

        if data["rule"] not in rule_names() or "algorithm" in data:
            raise StudySpecError(f"{where}: rule {data['rule']!r} is not one of {list(rule_names())}.")
        return Advice("rule", name=data["rule"])
    algorithm = data.get("algorithm", "AdherenceDQN")
    if algorithm not in ALGORITHMS:
        raise StudySpecError(f"{where}: key 'algorithm' must be one of {ALGORITHMS}, got {algorithm!r}.")
    if not isinstance(data["model"], str):
        raise StudySpecError(f"{where}: key 'model' must be the path of a saved model (.zip), got {data['model']!r}.")
    path = (base_dir / data["model"]).resolve()
    if not path.is_file():
        raise StudySpecError(
            f"{where}: no model file {str(path)!r} (relative paths are read from the study file's folder)."
        )
    return Advice("model", path=path, algorithm=algorithm)


def _pace(value: Any, env: LaneChangeConfig, where: str) -> Pace:
    data = _mapping(value, where)
    _known(data, ("decision_seconds", "advance_on_key"), where)
    seconds = data.get("decision_seconds", env.decision_period)
    if isinstance(seconds, bool) or not isinstance(seconds, (int, float)) or not 0.01 <= seconds <= 60:
        raise StudySpecError(f"{where}: key 'decision_seconds' must be a number in [0.01, 60] s, got {seconds!r}.")
    advance = data.get("advance_on_key", False)
    if not isinstance(advance, bool):
        raise StudySpecError(f"{where}: key 'advance_on_key' must be true or false, got {advance!r}.")
    return Pace(float(seconds), advance)
