"""Confirming learner settings of the scenario selection beyond its 100 selection episodes (issue 21, must-show 1).

The selection (:mod:`benchmarks.scenario_selection`) judges each setting on 100 episodes, whose draw moves every
difference from a rule by a standard error of about 2: too few to tell a gain of a fraction of a point. A setting is
confirmed in stages, each at theta 0.5 in one of the selection's envs (``situations_crash`` unless named), against
the driver alone and every constant and scripted rule on the same episodes, each with the rule of choice written
down before its runs (docs/situations.md):

- ``validation``: the selection's training seeds 700-704 (the same models: training does not depend on the test
  episodes) on 1000 validation episodes that no other result uses (seeds 2,300,000+);
- ``more_validation``: only for a setting whose CI across seeds is above 0 in ``validation`` (where 1000 episodes
  were too few for the other CI): the same models on 10,000 more validation episodes (seeds 2,400,000+);
- ``holdout``: only once ``more_validation`` is met: the training seeds 800-809 and 10,000 test episodes at seeds
  16,000,000+ (learning-curve points at 17,000,000+) that every earlier result left unused;
- ``slow_validation`` (session 46): the setting that explores around the rule, in the candidate ``slow_vehicles``
  (two slow vehicles among the random ones): seeds 700-704 on 10,000 validation episodes at 3,100,000+ (not met);
- ``slow_route_validation`` and ``slow_holdout`` (session 47): the same, its deviations also never adding a lane
  change to those still to make to the destination's lanes: seeds 700-704 on 10,000 validation episodes at
  3,500,000+, then, only if met, the fresh seeds 1100-1109 on 10,000 test episodes at 20,000,000+ (curves at
  21,000,000+).
- ``unchecked_validation`` and ``unchecked_holdout`` (session 49, situations_crash): the use of ``more_validation``'s
  setting that also deviates where the rule's 1 s check forbids: seeds 700-704 on 10,000 validation episodes at
  3,800,000+, then, only if met, the fresh seeds 1200-1209 on 10,000 test episodes at 22,000,000+ (curves at
  23,000,000+).

A stage is met only if the setting minus the best rule has a 95 % CI above 0 both across training seeds and with the
episodes resampled too (:func:`~benchmarks.runner.stats.difference_over_episodes`): every run and the rule play the
same episodes, whose draw moves every difference together.

    python -m benchmarks.situations_confirmation --estimate-only          # the time it takes
    python -m benchmarks.situations_confirmation --stage validation --output
    python -m benchmarks.situations_confirmation --stage more_validation --output
    python -m benchmarks.situations_confirmation --stage holdout --output   # refused until more_validation is met
    python -m benchmarks.situations_confirmation --stage slow_validation --output
    python -m benchmarks.situations_confirmation --stage slow_route_validation --output
    python -m benchmarks.situations_confirmation --stage slow_holdout --output   # until slow_route_validation is met
    python -m benchmarks.situations_confirmation --stage unchecked_validation --output
    python -m benchmarks.situations_confirmation --stage unchecked_holdout --output  # once unchecked_validation is met

Outputs: ``situations_confirmation.md`` and the tidy per-run table ``situations_confirmation_runs.csv``.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
from typing import Any, NamedTuple

import numpy as np
import pandas as pd

from benchmarks import scenario_selection as selection
from benchmarks.runner import stats
from benchmarks.runner.cache import inputs_fingerprint, load_all
from benchmarks.runner.cli import add_run_arguments, apply_run_arguments, run_and_report
from benchmarks.runner.maps import timing_report
from benchmarks.runner.provenance import provenance_markdown, run_commits_markdown
from benchmarks.runner.rule_comparison import RULES_NOTE, best_rule, excludes_zero, minus_each_rule_table, minus_rule
from benchmarks.runner.specs import METHODS, PAPER_THETA, Budget, RunSpec
from benchmarks.runner.tables import tidy_table

#: The settings confirmed, each with its rule of choice written before its runs (docs/situations.md): the closest to
#: the rule on the selection episodes (session 44), then the same use of the rule's value learnt from the rule's own
#: drives (session 45; in slow_vehicles too, session 46), and that use never away from the destination's lanes
#: (slow_vehicles, session 47) or also against the 1 s check (session 49).
CONFIRMED_METHODS = ("adherence_dqn_ttc_target_checked", "adherence_dqn_ttc_reference_checked")
ROUTE_KEPT = "adherence_dqn_ttc_reference_route_kept"
#: Session 49: the same models' deviations also where the rule's 1 s check forbids them (situations_crash).
UNCHECKED = "adherence_dqn_ttc_reference_unchecked"
PRESET = "situations_confirmation"
_CHOSEN = selection.BUDGETS[selection.CHOSEN_PRESET]


@dataclasses.dataclass(frozen=True)
class Stage:
    """One stage: its runs' budget (the selection's training, its own test episodes) and training seeds.

    :param after: the stage whose verdicts decide which settings this one runs (None: every setting)
    :param needs: what a setting needs there: ``"met"`` (both CIs above 0) or ``"seeds"`` (the CI across seeds above
        0: the episodes were too few to tell)
    :param candidate: the scenario selection's candidate env the stage plays
    :param methods: the settings the stage may run
    """

    budget: Budget
    seeds: tuple[int, ...]
    after: str | None = None
    needs: str = "met"
    candidate: str = "situations_crash"
    methods: tuple[str, ...] = CONFIRMED_METHODS


STAGES = {
    "validation": Stage(dataclasses.replace(_CHOSEN, test_seed_start=2_300_000, n_test_episodes=1000),
                        tuple(range(700, 705))),
    "more_validation": Stage(dataclasses.replace(_CHOSEN, test_seed_start=2_400_000, n_test_episodes=10_000),
                             tuple(range(700, 705)), after="validation", needs="seeds"),
    "holdout": Stage(dataclasses.replace(_CHOSEN, test_seed_start=16_000_000, validation_seed_start=17_000_000,
                                         n_test_episodes=10_000), tuple(range(800, 810)), after="more_validation"),
    # Session 46: the setting exploring around the rule, in the candidate with the most room for a planner (slow
    # vehicles on the rule's outer lane), where passing them is a frequent gain, not a rare one.
    "slow_validation": Stage(dataclasses.replace(_CHOSEN, test_seed_start=3_100_000, n_test_episodes=10_000),
                             tuple(range(700, 705)), candidate="slow_vehicles", methods=CONFIRMED_METHODS[1:]),
    # Session 47: the same models (the test's use changes no training), their deviations never away from the route:
    # most of the deviations there were changes away from the destination's lanes, and lost route.
    "slow_route_validation": Stage(dataclasses.replace(_CHOSEN, test_seed_start=3_500_000, n_test_episodes=10_000),
                                   tuple(range(700, 705)), candidate="slow_vehicles", methods=(ROUTE_KEPT,)),
    "slow_holdout": Stage(dataclasses.replace(_CHOSEN, test_seed_start=20_000_000, validation_seed_start=21_000_000,
                                              n_test_episodes=10_000), tuple(range(1100, 1110)),
                          after="slow_route_validation", candidate="slow_vehicles", methods=(ROUTE_KEPT,)),
    # Session 49: the models of ``more_validation`` (the test's use changes no training), deviating also where the
    # 1 s check forbids: there the values' gaps agreed with the planner's gains most (benchmarks.value_ceiling).
    "unchecked_validation": Stage(dataclasses.replace(_CHOSEN, test_seed_start=3_800_000, n_test_episodes=10_000),
                                  tuple(range(700, 705)), methods=(UNCHECKED,)),
    "unchecked_holdout": Stage(dataclasses.replace(_CHOSEN, test_seed_start=22_000_000,
                                                   validation_seed_start=23_000_000, n_test_episodes=10_000),
                               tuple(range(1200, 1210)), after="unchecked_validation", methods=(UNCHECKED,)),
}  # fmt: skip


class Verdict(NamedTuple):
    """A setting minus the best rule on one stage: whether both CIs, and the one across seeds, are above 0."""

    met: bool
    above_across_seeds: bool
    text: str


def stage_specs(stage: str, methods: tuple[str, ...] | None = None) -> list[RunSpec]:
    """The driver alone and every rule (one run each), then each of ``methods`` (the stage's) on its seeds."""
    own = STAGES[stage]
    config = tuple(selection.CANDIDATES[own.candidate].items())
    runs = [("baseline", 0), *((rule, 0) for rule in selection.ALL_RULES),
            *((method, seed) for method in (own.methods if methods is None else methods) for seed in own.seeds)]
    return [selection.CandidateRun(f"{PRESET}_{stage}", method, PAPER_THETA, seed, own.budget, METHODS[method],
                                   config, own.candidate) for method, seed in runs]  # fmt: skip


def stage_results(results: list[dict[str, Any]], stage: str) -> list[dict[str, Any]]:
    """The results of ``stage``'s runs (the stages' test episodes differ, so their inputs do)."""
    own = {inputs_fingerprint(spec) for spec in stage_specs(stage)}
    return [result for result in results if result["inputs"] in own]


def verdict(results: list[dict[str, Any]], stage: str, method: str) -> Verdict:
    """Whether ``method`` meets ``stage``, and the markdown that says why: its two CIs minus the best rule."""
    runs = tidy_table(results, baseline_thetas=(PAPER_THETA,))
    best = best_rule(runs, PAPER_THETA) if len(runs) else None
    own = sorted((r for r in results if r["spec"]["method"] == method), key=lambda r: r["spec"]["seed"])
    if best is None or len(own) < 2:
        return Verdict(False, False, f"`{method}`: fewer than two runs, or no rule run yet: no verdict.")
    rule_episodes = next(r["test"] for r in results if r["spec"]["method"] == best[0])
    episodes = np.array([[episode["return"] for episode in r["test"]] for r in own])
    across_seeds = minus_rule(episodes.mean(axis=1), best[1])
    both = stats.difference_over_episodes(episodes, np.array([[episode["return"] for episode in rule_episodes]]))
    complete = len(own) == len(STAGES[stage].seeds)
    met = across_seeds.low > 0 and both.low > 0 and complete
    text = (f"`{method}` minus the best rule ({best[0]}, {best[1]:.2f}), IQM over {len(own)} training seeds: "
            f"{across_seeds.format()} across seeds (CI excludes 0: {excludes_zero(across_seeds)}), {both.format()} "
            f"with the {episodes.shape[1]} episodes resampled too (excludes 0: {excludes_zero(both)}). "
            + ("**Met**: both CIs are above 0 on all the stage's seeds." if met else
               f"**Not met** ({len(own)} of {len(STAGES[stage].seeds)} seeds run; met needs both CIs above 0 on "
               "all of them)."))  # fmt: skip
    return Verdict(met, across_seeds.low > 0 and complete, text)


def stage_section(results: list[dict[str, Any]], stage: str) -> str:
    """Markdown of one stage: its episodes, each run method's verdict and its minus-each-rule table, the crashes."""
    budget, seeds, candidate = STAGES[stage].budget, STAGES[stage].seeds, STAGES[stage].candidate
    own = stage_results(results, stage)
    head = (f"## Stage `{stage}`\n\nIn `{candidate}`; training seeds {seeds[0]}-{seeds[-1]}; {budget.n_test_episodes} "
            f"episodes at seeds {budget.test_seed_start}+ (learning curves at {budget.validation_seed_start}+).")
    if not own:
        return f"{head}\n\nNo run yet."
    runs = tidy_table(own, baseline_thetas=(PAPER_THETA,))
    crashes = ", ".join(f"{r['spec']['method']} (seed {r['spec']['seed']}): "
                        f"{sum(bool(episode.get('crashed')) for episode in r['test'])}" for r in own)  # fmt: skip
    methods = [method for method in STAGES[stage].methods if method in set(runs["method"])]
    parts = [part for method in methods
             for part in (verdict(own, stage, method).text, minus_each_rule_table(runs, method, PAPER_THETA))]
    return "\n\n".join([head, *parts, f"Crashes: {crashes}."])  # fmt: skip


def report(output_dir: str, results: list[dict[str, Any]], run_provenance: dict[str, str], timing: str) -> str:
    """Write the tidy table and the markdown report of both stages; return the markdown."""
    frames = [tidy_table(own, baseline_thetas=(PAPER_THETA,)).assign(stage=stage)
              for stage in STAGES if (own := stage_results(results, stage))]  # fmt: skip
    pd.concat(frames, ignore_index=True).to_csv(os.path.join(output_dir, f"{PRESET}_runs.csv"), index=False)
    markdown = "\n\n".join([
        "# Confirming learner settings beyond the selection episodes: LaneChangeSituations-v0, theta 0.5",
        provenance_markdown(run_provenance).rstrip(), run_commits_markdown(result["commit"] for result in results),
        "Confirmed: " + ", ".join(f"`{method}` ({METHODS[method].label})" for method in
                                  dict.fromkeys(method for stage in STAGES.values() for method in stage.methods))
        + f"; {_CHOSEN.n_timesteps} training steps, zoo set `{_CHOSEN.zoo_set}`, in each stage's env. {RULES_NOTE}",
        *(stage_section(results, stage) for stage in STAGES), "## Time", timing,
    ])  # fmt: skip
    with open(os.path.join(output_dir, f"{PRESET}.md"), "w") as file:
        file.write(markdown + "\n")
    return markdown


def main(argv: list[str] | None = None) -> None:
    """Run what is missing of a stage (cached, resumable) and report on every cached run of both.

    A stage with ``after`` runs only the settings that pass its ``needs`` on that stage.
    """
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stage", choices=sorted(STAGES), default="validation", help="the stage to run")
    parser.add_argument("--estimate-only", action="store_true", help="run nothing: report and estimate the time")
    add_run_arguments(parser)
    args = parser.parse_args(argv)
    stage = STAGES[args.stage]
    methods = stage.methods
    if stage.after is not None and not args.estimate_only:
        cached, _ = load_all(stage_specs(stage.after), apply_run_arguments(args)[0])
        verdicts = [verdict(cached, stage.after, method) for method in stage.methods]
        methods = tuple(method for method, result in zip(stage.methods, verdicts, strict=True)
                        if (result.met if stage.needs == "met" else result.above_across_seeds))  # fmt: skip
        if not methods:
            needs = "met" if stage.needs == "met" else "had its CI across seeds above 0 in"
            parser.error(f"the {args.stage} stage runs only a setting that {needs} the {stage.after} stage, and none "
                         "did: " + " ".join(result.text for result in verdicts))  # fmt: skip
    whole = [spec for stage in STAGES for spec in stage_specs(stage)]
    run_and_report(
        args, stage_specs(args.stage, methods), whole,
        lambda results, missing: timing_report(results, whole, missing, 2, "confirmation"), report,
        args.estimate_only,
    )  # fmt: skip


if __name__ == "__main__":
    main()
