"""The study file's checks (a clear error per bad key), the protocol's message checks, the log directory check."""

from __future__ import annotations

import json

import pytest

from sb3_adherence.study.__main__ import main
from sb3_adherence.study.logs import check_log_dir
from sb3_adherence.study.server import ProtocolError, parse_message
from sb3_adherence.study.spec import StudySpec, StudySpecError

BLOCK = {"name": "alone", "advice": "none", "episodes": 2}


def spec(tmp_path, **data):
    return StudySpec.from_dict({"blocks": [BLOCK], **data}, base_dir=tmp_path)


def test_the_example_study_and_defaults(tmp_path):
    example = StudySpec.example()
    assert [block.advice.kind for block in example.blocks] == ["none", "rule"]
    assert example.env.theta == 1.0 and example.pace.decision_seconds == example.env.decision_period
    study = spec(tmp_path, env={"time_limit_s": 30}, pace={"decision_seconds": 0.5})
    assert study.blocks[0].seeds == (0, 1) and study.env.time_limit_s == 30 and study.randomize_block_order


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"blocks": [BLOCK], "colour": 1}, r"unknown key\(s\) \['colour'\]"),
        ({"blocks": []}, "'blocks' must be a non-empty list"),
        ({"blocks": [{**BLOCK, "name": "a b"}]}, "blocks\\[0\\]: key 'name'"),
        ({"blocks": [BLOCK, BLOCK]}, "block names"),
        ({"blocks": [{**BLOCK, "episodes": 0}]}, "'episodes' must be an integer"),
        ({"blocks": [{"name": "a", "seeds": [1, -2]}]}, "'seeds' must be a non-empty list"),
        ({"blocks": [{**BLOCK, "seeds": [1], "episodes": 1}]}, "either 'seeds'"),
        ({"blocks": [{**BLOCK, "advice": {"rule": "always_fast"}}]}, "rule 'always_fast' is not one of"),
        ({"blocks": [{**BLOCK, "advice": {"model": "missing.zip"}}]}, "no model file"),
        ({"blocks": [{**BLOCK, "advice": {"model": "m.zip", "algorithm": "PPO"}}]}, "'algorithm' must be one of"),
        ({"blocks": [BLOCK], "env": {"theta": 0.5}}, "the person is the human"),
        ({"blocks": [BLOCK], "env": {"lanes_count": 1}}, "key 'env'.*lanes_count"),
        ({"blocks": [BLOCK], "pace": {"decision_seconds": 0}}, "'decision_seconds'"),
        ({"blocks": [BLOCK], "study": "../x"}, "key 'study'"),
        ({"blocks": [BLOCK], "randomize_block_order": "yes"}, "'randomize_block_order'"),
    ],
)
def test_a_bad_key_is_named(tmp_path, data, message):
    with pytest.raises(StudySpecError, match=message):
        StudySpec.from_dict(data, base_dir=tmp_path)


def test_study_files_from_disk(tmp_path):
    path = tmp_path / "study.yml"
    path.write_text("blocks: [{name: a, episodes: 1}]\n")
    assert StudySpec.load(path).blocks[0].name == "a"
    path.write_text("blocks: [unclosed\n")
    with pytest.raises(StudySpecError, match="not valid YAML"):
        StudySpec.load(path)
    with pytest.raises(StudySpecError, match="No study file"):
        StudySpec.load(tmp_path / "missing.yml")


@pytest.mark.parametrize(
    "message",
    [
        "not json",
        json.dumps([1]),
        json.dumps({"type": "hello"}),
        json.dumps({"type": "start", "participant": "../etc", "consent": True}),
        json.dumps({"type": "start", "participant": "P1", "consent": "yes"}),
        json.dumps({"type": "start", "participant": "P1", "consent": True, "name": "Ann"}),
        json.dumps({"type": "action", "step": 0, "action": 3, "reaction_ms": 5}),
        json.dumps({"type": "action", "step": True, "action": 1, "reaction_ms": 5}),
        json.dumps({"type": "action", "step": 0, "action": 1, "reaction_ms": -1}),
        json.dumps({"type": "pause", "x": 1}),
        "x" * 2000,
    ],
)
def test_malformed_messages_are_refused(message):
    with pytest.raises(ProtocolError):
        parse_message(message)


def test_valid_messages_pass():
    assert parse_message(json.dumps({"type": "action", "step": 3, "action": 2, "reaction_ms": 412.5}))["action"] == 2
    assert parse_message(json.dumps({"type": "start", "participant": "P-01", "consent": True}))["type"] == "start"


def test_an_unwritable_log_dir_is_an_error_at_start(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(ValueError, match="not a writable directory"):
        check_log_dir(blocker / "logs")
    assert main(["serve", "--example", "--log-dir", str(blocker / "logs")]) == 2
    assert "--log-dir" in capsys.readouterr().err
