"""The study-recommender benchmark end to end on its tiny preset: the participant's study, its fit, both learners,
the rules and the person alone against the fitted person, the report, and a second call that redoes no run."""

from __future__ import annotations

import os

import pandas as pd

from benchmarks import study_recommender
from benchmarks.runner.specs import RULE_METHODS
from benchmarks.runner.study_runs import FROM_LOGS, GENERIC, PERSON_ALONE


def test_the_tiny_preset_runs_every_stage_and_resumes(tmp_path):
    arguments = ["--preset", "tiny", "--results-dir", str(tmp_path), "--workers", "1", "--bootstrap-reps", "200"]
    study_recommender.main(arguments)
    runs = pd.read_csv(tmp_path / "study_recommender_tiny_runs.csv")
    test = runs[runs["split"] == "test"]
    assert set(test["method"]) == {FROM_LOGS, GENERIC, PERSON_ALONE, *RULE_METHODS}
    assert (test.groupby("method").size()[[FROM_LOGS, GENERIC]] == 2).all()  # two training seeds each
    assert (test[test["method"].isin([FROM_LOGS, GENERIC])]["n_updates"] > 0).all()
    assert runs["theta"].nunique() == 1  # every run meets the one fitted person
    text = (tmp_path / "study_recommender_tiny.md").read_text()
    assert "contextual preferred" in text  # the fit of the situation-dependent participant
    assert "- learnt from the logs - generic: test return IQM difference " in text
    assert "test return - best rule" in text and "| fastest_straight_lane |" in text.replace("| 0.", "|")

    folder = tmp_path / "runs" / "study_recommender_tiny"
    before = {name: os.path.getmtime(folder / name) for name in os.listdir(folder)}
    assert len(before) == 2 * 2 + 1 + len(RULE_METHODS)
    study_recommender.main(arguments)  # the same study and fit: every run comes from the cache
    assert before == {name: os.path.getmtime(folder / name) for name in os.listdir(folder)}
