"""The room screen: its episodes apart from every other benchmark's, its rule as written, its report from the cache."""

import os

import numpy as np
import pandas as pd
import pytest

from benchmarks import scenario_map, situation_room
from benchmarks import scenario_selection as selection


def seeds(budget):
    return set(budget.test_seeds) | set(budget.validation_seeds)


def test_the_screen_plays_episodes_that_neither_the_selection_nor_the_map_plays():
    room = seeds(situation_room.BUDGETS["full"])
    others = set().union(*(seeds(budget) for budget in selection.BUDGETS.values()))
    others |= set().union(*(seeds(preset.budget) for preset in scenario_map.SCENARIOS.values()))
    assert len(room) == situation_room.N_EPISODES + 1 and not room & others


def test_every_candidate_is_situations_crash_with_only_its_own_keys_changed():
    reference = selection.CANDIDATES["situations_crash"]
    assert situation_room.CANDIDATES["situations_crash"] == reference
    for name, changes in situation_room.CHANGES.items():
        candidate = situation_room.CANDIDATES[name]
        assert {key for key in candidate if candidate[key] != reference.get(key)} == set(changes)


def rooms(**rows):
    """A room table as :func:`situation_room.room_table` makes it: candidate -> (lower bound, point)."""
    return pd.DataFrame([{"candidate": name, "room low": low, "room point": point}
                         for name, (low, point) in rows.items()])  # fmt: skip


def test_the_screen_passes_only_a_lower_bound_above_the_reference_room_and_the_largest_of_several():
    verdict = situation_room.screen_verdict
    assert "no candidate" in verdict(rooms(situations_crash=(0.0, 3.0), busy=(2.9, 9.0)))
    assert "**busy**" in verdict(rooms(situations_crash=(0.0, 3.0), busy=(3.1, 9.0)))
    assert "**dense**" in verdict(rooms(situations_crash=(0.0, 3.0), busy=(3.1, 9.0), dense=(4.0, 5.0)))
    assert "cannot be applied" in verdict(rooms(busy=(3.1, 9.0)))  # no reference run yet
    assert "cannot be applied" in verdict(rooms(situations_crash=(np.nan, np.nan), busy=(3.1, 9.0)))  # its rules only


def test_a_run_is_of_the_candidate_with_its_very_keys_and_another_setting_is_refused_by_name():
    one_turn_lane = {"spec": {"env_config": {key: list(value) if isinstance(value, tuple) else value  # as JSON has it
                                             for key, value in situation_room.CANDIDATES["one_turn_lane"].items()}}}
    # situations_crash's keys all match too: only the same set of keys tells them apart.
    assert selection.candidate_of(one_turn_lane, situation_room.CANDIDATES) == "one_turn_lane"
    with pytest.raises(ValueError, match="no candidate of"):
        selection.candidate_of({"spec": {"env_config": {"crash_penalty": 1.0}}}, situation_room.CANDIDATES)


def test_tiny_screen_runs_every_untrained_method_and_reports_the_room_from_the_cache(tmp_path, capsys):
    arguments = ["--preset", "tiny", "--candidates", "situations_crash", "--workers", "2",
                 "--results-dir", str(tmp_path)]  # fmt: skip
    situation_room.main(arguments)
    cache = tmp_path / "runs" / "situation_room_tiny"
    made = {name: os.path.getmtime(cache / name) for name in os.listdir(cache)}
    assert len(made) == len(situation_room.UNTRAINED)  # one run each, no model kept (nothing trains)
    report = (tmp_path / "situation_room_tiny.md").read_text()
    room = report.split("## Room per candidate")[1].split("##")[0]
    row = next(line for line in room.splitlines() if line.startswith("| situations_crash |")).strip("|").split("|")
    candidate, changes, best_rule, best_constant = (cell.strip() for cell in row[:4])
    assert changes == "(the reference)" and not best_rule.startswith(situation_room.PLANNER)  # a reference, no rule
    assert best_constant.split(" ")[0] in situation_room.CONSTANTS
    every = report.split("## Every untrained method's mean return")[1].split("##")[0]
    assert all(f"| {method} |" in every for method in situation_room.UNTRAINED)
    assert "cannot be applied" not in report.split("## Verdict")[1]  # the reference's planner ran

    situation_room.main([*arguments, "--estimate-only"])  # from the cache: nothing redone
    assert {name: os.path.getmtime(cache / name) for name in made} == made
    capsys.readouterr()
