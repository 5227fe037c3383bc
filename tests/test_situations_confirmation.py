"""Confirming a setting beyond the selection episodes (``benchmarks.situations_confirmation``): episodes and seeds
no other result uses, the selection's models in the validation stage, and a holdout refused until it is met."""

import dataclasses

import pytest
from test_scenario_map import earlier_specs, episode_seeds

from benchmarks import scenario_map
from benchmarks import scenario_selection as selection
from benchmarks import situations_confirmation as confirmation
from benchmarks.runner.cache import inputs_fingerprint
from benchmarks.runner.specs import METHODS


def other_specs():
    """Every run of the other benchmarks of the situations and before them."""
    maps = (spec for name in scenario_map.SCENARIOS for spec in scenario_map.scenario_specs(name))
    chosen = selection.BUDGETS[selection.CHOSEN_PRESET]
    return [*earlier_specs(), *maps, *selection.all_specs("p", chosen, tuple(range(700, 705)))]


def used_before(stages=()):
    """The episode seeds and training seeds of the other benchmarks and of ``stages``."""
    others = other_specs()
    episodes = set().union(*(episode_seeds(budget) for budget in {spec.budget for spec in others}),
                           *(episode_seeds(stage.budget) for stage in stages))  # fmt: skip
    trained = {spec.seed for spec in others if spec.definition.algo is not None}
    return episodes, trained | {seed for stage in stages for seed in stage.seeds}


def test_each_stage_plays_episodes_no_other_benchmark_uses_and_the_holdout_trains_on_fresh_seeds():
    used, trained_before = used_before()
    stages = [confirmation.STAGES[name] for name in ("validation", "more_validation", "holdout")]
    for index, stage in enumerate(stages):
        assert not set(stage.budget.test_seeds) & used
        for later in stages[index + 1:]:
            assert not set(stage.budget.test_seeds) & episode_seeds(later.budget)
    validation, more, holdout = stages
    assert [stage.budget.n_test_episodes for stage in stages] == [1000, 10_000, 10_000]
    assert more.seeds == validation.seeds and (more.after, more.needs, holdout.after) == (
        "validation", "seeds", "more_validation")
    assert not set(holdout.seeds) & trained_before and not set(holdout.budget.validation_seeds) & used


def test_the_slow_vehicles_stages_play_episodes_and_train_seeds_no_earlier_stage_or_benchmark_used():
    used, trained_before = used_before([confirmation.STAGES[name] for name in ("validation", "more_validation",
                                                                               "holdout")])  # fmt: skip
    validation, route, holdout = (confirmation.STAGES[name] for name in ("slow_validation", "slow_route_validation",
                                                                         "slow_holdout"))  # fmt: skip
    assert not set(validation.budget.test_seeds) & used
    # The route-kept stage was chosen from a trace of slow_validation's drives (and scratch probes at 3,200,000+):
    # it plays none of them.
    assert not set(route.budget.test_seeds) & (used | set(validation.budget.test_seeds) | set(range(3_200_000,
                                                                                                 3_400_000)))
    assert not episode_seeds(holdout.budget) & (used | set(validation.budget.test_seeds) | set(route.budget.test_seeds))
    assert validation.seeds == route.seeds == tuple(range(700, 705)) and not set(holdout.seeds) & trained_before
    assert (holdout.after, holdout.needs, holdout.methods) == ("slow_route_validation", "met", route.methods)
    assert {stage.candidate for stage in (validation, route, holdout)} == {"slow_vehicles"}
    for stage in ("slow_validation", "slow_route_validation"):
        specs, methods = confirmation.stage_specs(stage), confirmation.STAGES[stage].methods
        assert {spec.method for spec in specs} == {"baseline", *selection.ALL_RULES, *methods}
        assert all(dict(spec.env_config)["slow_vehicles_count"] == 2 for spec in specs)


def test_the_route_kept_setting_trains_as_the_checked_one_and_only_restricts_its_use():
    checked, kept = (METHODS[name] for name in ("adherence_dqn_ttc_reference_checked", confirmation.ROUTE_KEPT))
    assert dataclasses.replace(kept, label=checked.label, route_kept=False) == checked and kept.route_kept
    first, second = (confirmation.stage_specs(stage, (method,))[-1] for stage, method in (
        ("slow_validation", "adherence_dqn_ttc_reference_checked"), ("slow_route_validation", confirmation.ROUTE_KEPT)))
    assert (first.seed, first.env_config, first.budget.validation_seeds) == (
        second.seed, second.env_config, second.budget.validation_seeds)
    assert inputs_fingerprint(first) != inputs_fingerprint(second)


def test_the_validation_stage_trains_the_selection_models_and_every_rule_plays_its_episodes():
    specs, methods = confirmation.stage_specs("validation"), confirmation.CONFIRMED_METHODS
    candidate = confirmation.STAGES["validation"].candidate
    selected = {(spec.method, spec.seed): spec for spec in selection.all_specs(
        "p", selection.BUDGETS[selection.CHOSEN_PRESET], tuple(range(700, 705)),
        candidates=(candidate,), learned=methods) if spec.method in methods}  # fmt: skip
    for spec in (spec for spec in specs if spec.method in methods):
        # The training the selection's run would have (env, seed, steps, curve episodes); only the test episodes
        # differ (the first setting's runs were the selection's).
        same = selected[spec.method, spec.seed]
        assert (spec.env_config, spec.budget.validation_seeds) == (same.env_config, same.budget.validation_seeds)
        assert dataclasses.replace(spec.budget, test_seed_start=same.budget.test_seed_start,
                                   n_test_episodes=same.budget.n_test_episodes) == same.budget  # fmt: skip
    assert {spec.method for spec in specs} == {"baseline", *selection.ALL_RULES, *methods}
    assert len({spec.name for spec in specs}) == len(specs)
    assert not {inputs_fingerprint(spec) for spec in specs} & {inputs_fingerprint(spec) for spec in selected.values()}


@pytest.mark.usefixtures("one_torch_thread")
def test_a_tiny_validation_reports_both_cis_and_the_later_stages_wait_for_its_verdicts(tmp_path, monkeypatch, capsys):
    def tiny(stage):
        budget = dataclasses.replace(selection.BUDGETS["tiny"], n_test_episodes=4,
                                     test_seed_start=stage.budget.test_seed_start)  # fmt: skip
        return dataclasses.replace(stage, budget=budget, seeds=stage.seeds[:2])

    monkeypatch.setattr(confirmation, "STAGES", {name: tiny(stage) for name, stage in confirmation.STAGES.items()})
    arguments = ["--workers", "1", "--bootstrap-reps", "200", "--results-dir", str(tmp_path)]
    with pytest.raises(SystemExit):  # no validation run yet
        confirmation.main(["--stage", "holdout", *arguments])
    assert "the holdout stage runs only a setting that met the more_validation stage" in capsys.readouterr().err
    confirmation.main(["--stage", "validation", *arguments])
    text = (tmp_path / "situations_confirmation.md").read_text()
    assert "with the 4 episodes resampled too" in text
    assert "## Stage `holdout`\n\nIn `situations_crash`; training seeds 800-801" in text
    assert text.count("| destination_outer_lane") >= 2  # every rule's row, the TTC rule's too
    # With the validation runs there, the holdout still waits for their verdict.
    monkeypatch.setattr(confirmation, "verdict",
                        lambda results, stage, method: confirmation.Verdict(False, False, "not above the rule"))
    for stage in ("more_validation", "holdout"):
        with pytest.raises(SystemExit):
            confirmation.main(["--stage", stage, *arguments])
        assert "not above the rule" in capsys.readouterr().err
    # A setting above the rule across seeds only (not met) goes on to more episodes, and only it.
    first, second = confirmation.CONFIRMED_METHODS
    monkeypatch.setattr(confirmation, "verdict", lambda results, stage, method: confirmation.Verdict(
        False, method == second, "above across seeds only"))
    confirmation.main(["--stage", "more_validation", *arguments])
    more = {path.name for path in (tmp_path / "runs" / "situations_confirmation_more_validation").iterdir()}
    assert any(name.startswith(second) for name in more) and not any(name.startswith(first) for name in more)
    with pytest.raises(SystemExit):  # and is not met there
        confirmation.main(["--stage", "holdout", *arguments])


def test_the_unchecked_stages_play_episodes_and_train_seeds_no_earlier_stage_benchmark_or_diagnosis_used():
    from benchmarks import value_diagnosis as diagnosis

    earlier = [stage for name, stage in confirmation.STAGES.items() if not name.startswith("unchecked")]
    used, trained_before = used_before(earlier)
    # Chosen from the value diagnosis's episodes (and scratch probes): the stages play none of them.
    chosen_on = set(range(diagnosis.SEED_START, diagnosis.SEED_START + diagnosis.N_EPISODES)) | set(
        range(2_900_000, 3_000_000)) | set(range(3_200_000, 3_400_000))
    validation, holdout = (confirmation.STAGES[name] for name in ("unchecked_validation", "unchecked_holdout"))
    assert not set(validation.budget.test_seeds) & (used | chosen_on)
    assert not episode_seeds(holdout.budget) & (used | chosen_on | set(validation.budget.test_seeds))
    assert validation.seeds == confirmation.STAGES["more_validation"].seeds and not set(holdout.seeds) & trained_before
    assert (holdout.after, holdout.needs, holdout.methods) == ("unchecked_validation", "met", validation.methods)
    assert {validation.candidate, holdout.candidate} == {"situations_crash"}
    assert {spec.method for spec in confirmation.stage_specs("unchecked_validation")} == {
        "baseline", *selection.ALL_RULES, confirmation.UNCHECKED}


def test_the_unchecked_setting_trains_as_the_checked_one_and_only_widens_its_use():
    checked, unchecked = (METHODS[name] for name in ("adherence_dqn_ttc_reference_checked", confirmation.UNCHECKED))
    assert not unchecked.ttc_checked
    assert dataclasses.replace(unchecked, label=checked.label, ttc_checked=True) == checked
    first, second = (confirmation.stage_specs(stage, (method,))[-1] for stage, method in (
        ("more_validation", "adherence_dqn_ttc_reference_checked"), ("unchecked_validation", confirmation.UNCHECKED)))
    assert (first.seed, first.env_config, first.budget.validation_seeds) == (
        second.seed, second.env_config, second.budget.validation_seeds)
    assert inputs_fingerprint(first) != inputs_fingerprint(second)
