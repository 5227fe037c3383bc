"""The study's logs exported: a scripted participant plays in-process through the server's session code, the logs go
to Minari (every complete episode, the advice and the block in each step's infos) and back field by field, and d3rlpy
trains on them; the command line says which episodes were cut, and refuses what it cannot export."""

from __future__ import annotations

import json

import numpy as np
import pytest

from sb3_adherence import OfflineDataset
from sb3_adherence.study.__main__ import main
from sb3_adherence.study.export import NO_RECOMMENDATION
from sb3_adherence.study.logs import EPISODE_START, check_log_dir, log_files, read_logs
from sb3_adherence.study.scripted import ScriptedParticipant, play_session
from sb3_adherence.study.spec import StudySpec

minari = pytest.importorskip("minari")

STUDY = """
study: export-test
randomize_block_order: false
pace: {decision_seconds: 6.0, advance_on_key: true}
blocks:
  - {name: alone, advice: none, episodes: 2, first_seed: 100}
  - {name: left, advice: {rule: constant_left}, episodes: 2, first_seed: 200}
"""


@pytest.fixture(autouse=True)
def minari_datasets(tmp_path, monkeypatch):
    """Every dataset of these tests under a tmp folder, never the user's ~/.minari."""
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))


@pytest.fixture
def study(tmp_path):
    """A played session (and a second one cut at its first episode, as a crash leaves it), and the study file."""
    (tmp_path / "study.yml").write_text(STUDY)
    spec = StudySpec.load(tmp_path / "study.yml")
    log_dir = check_log_dir(tmp_path / "logs")
    play_session(spec, log_dir, ScriptedParticipant("P1", lambda speed, u: 0.9 if speed < 30 else 0.2, seed=3))
    cut = log_dir / "session-cut.jsonl"
    cut.write_text("\n".join(json.dumps(record) for record in (
        {"record": "session", "session": "cut", "study": "export-test", "participant": "P2", "order_seed": 0,
         "block_order": ["alone", "left"], "started_ms": 0},
        {"record": EPISODE_START, "session": "cut", "participant": "P2", "study": "export-test", "block": "alone",
         "condition": "none", "episode": 0, "episode_seed": 100, "started_ms": 0},
    )) + "\n")  # fmt: skip
    return tmp_path, spec, log_dir


def test_the_logs_go_to_minari_and_back_field_by_field_and_d3rlpy_trains_on_them(study, capsys):
    from benchmarks.runner.d3rlpy_peers import mdp_dataset

    folder, spec, log_dir = study
    status = main(["export", "--log-dir", str(log_dir), "--study", str(folder / "study.yml"),
                   "--minari-id", "study/export-test-v0", "--offline", str(folder / "alone.npz")])  # fmt: skip
    printed = capsys.readouterr().out
    assert status == 0 and "1 cut before their end" in printed and "('cut', 0)" in printed
    decisions, episodes = read_logs(log_dir)
    complete = episodes[episodes["status"] == "complete"]
    dataset = minari.load_dataset("study/export-test-v0")
    assert dataset.total_episodes == len(complete) == 4 and dataset.total_steps == len(decisions)
    # The cut episode is named, not dropped silently.
    assert "(session, episode) [('cut', 0)]" in dataset.storage.metadata["description"]
    metadata = list(dataset.storage.get_episode_metadata(dataset.episode_indices))
    for episode, meta, (_, end) in zip(dataset.iterate_episodes(), metadata, complete.iterrows(), strict=True):
        rows = decisions[(decisions["session"] == end["session"]) & (decisions["episode"] == end["episode"])]
        n = len(rows)
        assert meta["block"] == end["block"] and meta["episode_seed"] == end["episode_seed"]
        assert meta["participant"] == "P1" and meta["outcome"] == end["outcome"]
        np.testing.assert_array_equal(episode.observations[:n], np.array(rows["observation"].tolist(), np.float32))
        np.testing.assert_array_equal(episode.observations[n], np.float32(end["final_observation"]))
        np.testing.assert_array_equal(episode.actions, rows["action"])
        np.testing.assert_allclose(episode.rewards, rows["reward"])
        assert episode.terminations[-1] == (end["outcome"] == "terminated") and not episode.terminations[:-1].any()
        assert episode.truncations[-1] == (end["outcome"] == "truncated") and not episode.truncations[:-1].any()
        advice = rows["recommendation"].fillna(NO_RECOMMENDATION).astype(int)
        np.testing.assert_array_equal(episode.infos["recommendation"], [*advice, NO_RECOMMENDATION])
        for name in ("block", "condition", "participant"):
            assert [value.decode() for value in episode.infos[name]] == [end[name]] * (n + 1)
    assert set(decisions["condition"]) == {"none", "rule:constant_left"}
    assert dataset.recover_environment().observation_space == dataset.observation_space

    alone = OfflineDataset.load(folder / "alone.npz")  # the OfflineDataset of the blocks without advice
    assert len(alone) == int(decisions["recommendation"].isna().sum()) and alone.n_episodes == 2

    import d3rlpy

    learner = d3rlpy.algos.DiscreteCQLConfig(batch_size=16).create(device="cpu:0")
    learner.fit(mdp_dataset(dataset), n_steps=20, n_steps_per_epoch=20, show_progress=False, save_interval=10**6,
                logger_adapter=d3rlpy.logging.NoopAdapterFactory())  # fmt: skip
    assert learner.predict(episode.observations[:3]).shape == (3,)


def test_the_in_process_participant_writes_the_browser_sessions_format(study):
    _, spec, log_dir = study
    (path,) = [path for path in log_files(log_dir) if path.name != "session-cut.jsonl"]
    records = [json.loads(line) for line in path.read_text().splitlines()]
    kinds = [record["record"] for record in records]
    assert kinds[0] == "session" and kinds.count("episode_start") == kinds.count("episode_end") == 4
    decision = next(record for record in records if record["record"] == "decision")
    for key in ("participant", "session", "block", "condition", "episode_seed", "step", "observation",
                "ego_speed_kmh", "allowed_left", "allowed_right", "recommendation", "action", "applied_action",
                "key_pressed", "reaction_ms", "shown_ms", "timestamp_ms", "reward"):  # fmt: skip
        assert key in decision, key
    assert records[0]["block_order"] == ["alone", "left"]  # randomize_block_order: false


def test_export_refuses_what_it_cannot_export(tmp_path, capsys):
    (tmp_path / "study.yml").write_text(STUDY)
    empty, study = check_log_dir(tmp_path / "empty"), str(tmp_path / "study.yml")
    assert main(["export", "--log-dir", str(empty), "--study", study, "--minari-id", "a/b-v0"]) == 2
    assert "holds no session log" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["export", "--log-dir", str(empty), "--study", study])
    assert "--minari-id ID and/or --offline PATH" in capsys.readouterr().err
    only_cut = check_log_dir(tmp_path / "cut")
    (only_cut / "session-x.jsonl").write_text(json.dumps({"record": "session", "session": "x", "participant": "P"})
                                              + "\n" + json.dumps({"record": EPISODE_START, "session": "x",
                                                                   "episode": 0}) + "\n")  # fmt: skip
    assert main(["export", "--log-dir", str(only_cut), "--example", "--minari-id", "a/b-v0"]) == 2
    assert "no complete episode" in capsys.readouterr().err
