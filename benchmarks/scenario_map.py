"""The evidence map per scenario: AdherenceDQN, Regular DQN, the driver alone and every rule that needs no learning.

A scenario is an env id and a zoo set (``Budget.env_id`` and ``Budget.zoo_set`` of a
:class:`~benchmarks.runner.maps.MapPreset`); its map is the adherence map's design (``benchmarks.adherence_map``,
built from the same pieces, :mod:`benchmarks.runner.maps`) on training seeds and test episodes that no earlier
result used, with 300 test episodes per final model (the adherence map's 100 did not carry over to another episode
set):

- ``situations``: ``LaneChangeSituations-v0`` (situations where the best advice changes) with the learner setting
  chosen on validation episodes (:data:`benchmarks.scenario_selection.CHOSEN_PRESET`: its zoo set, steps and curve
  points), its own scripted rules (:data:`~benchmarks.runner.specs.SITUATION_RULE_METHODS`) next to the constant and
  the scenario check's ones;
- ``paper_scenario``: the same design on ``LaneChange-v0`` (zoo set ``tuned``, 40k steps): the same table for the
  existing scenario, as found;
- ``situations_replication``: the ``situations`` map at theta 0.1 (where AdherenceDQN came out above every rule)
  on training seeds 900-909 and 2000 test episodes at 18_000_000+, with the rules against AdherenceDQN at
  theta 0.1;
- ``tiny``: every kind of run, a few hundred steps each, for the test suite.

At theta in {0.1, 0.2, 0.3, 0.5, 1.0}: 10 training seeds of AdherenceDQN (theta estimated online) and Regular DQN,
the scenario's budget with learning-curve points on validation episodes; the driver alone (one run); every rule,
one run at each theta on the same episodes. The report says, per scenario: AdherenceDQN at its rule theta (0.5 unless
said) minus each rule (IQM and mean difference, 95% CI across training seeds); every method's IQM return per theta;
AdherenceDQN - Regular DQN and P(AdherenceDQN > Regular DQN) per theta and budget.

    python -m benchmarks.scenario_map --scenarios situations --thetas 0.5 --seeds 5   # the must-show first
    python -m benchmarks.scenario_map --output                                       # both scenarios, committed
    python -m benchmarks.scenario_map --scenarios situations_replication --output    # theta 0.1 on fresh seeds
    python -m benchmarks.scenario_map --executor ray --address auto                  # as Ray tasks on a cluster

Runs are cached as they finish (resumable); every call reports on all the cached runs of its report's scenarios
(``scenario_map``: ``situations`` and ``paper_scenario``; ``scenario_map_replication``: ``situations_replication``;
``scenario_map_tiny``: ``tiny``). A scenario whose env
is not registered or whose zoo files are missing is named as such in the report and cannot be run.

Outputs: ``<report>_runs.csv`` (the tidy per-run rows of ``adherence_map_runs.csv`` with a ``scenario`` column
first; ``n_episodes`` is each row's episode count), ``<report>.md``, and per scenario
``scenario_map_<scenario>_heatmap.png`` and ``scenario_map_<scenario>_curves.png``.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
from typing import Any

import gymnasium as gym

from benchmarks import scenario_selection as selection
from benchmarks.runner import stats
from benchmarks.runner.cache import inputs_fingerprint
from benchmarks.runner.cli import add_run_arguments, count, run_and_report
from benchmarks.runner.maps import (
    METHOD_A,
    METHOD_B,
    MapPreset,
    compliance_estimate_table,
    difference_cells,
    difference_table,
    episodes_share_section,
    method_table,
    plot_heatmap,
    plot_learning_curves,
    preset_specs,
    rules_section,
    runs_present_table,
    timing_report,
)
from benchmarks.runner.paths import ROOT
from benchmarks.runner.provenance import provenance_markdown, run_commits_markdown
from benchmarks.runner.rule_comparison import RULES_NOTE, best_rule, minus_each_rule_table
from benchmarks.runner.specs import (
    MAP_BUDGET,
    METHODS,
    PAPER_THETA,
    RULE_METHODS,
    SITUATION_RULE_METHODS,
    TINY_BUDGET,
    Budget,
    RunSpec,
)
from benchmarks.runner.tables import tidy_table

THETAS = (0.1, 0.2, 0.3, 0.5, 1.0)


def _budget(base: Budget, test_seed_start: int, validation_seed_start: int, n_test_episodes: int = 300) -> Budget:
    """``base`` (its steps, zoo set and curve points) with its own test episodes and episode seeds."""
    return dataclasses.replace(
        base, n_test_episodes=n_test_episodes, test_seed_start=test_seed_start,
        validation_seed_start=validation_seed_start,
    )  # fmt: skip


#: Training seeds and episodes that no earlier result used (training seeds 0-4, 100-109, 200-204, 300-304 and
#: 500-509; episode seeds 0+, 1_000_000+ to 9_000_000+ by the million).
SCENARIOS: dict[str, MapPreset] = {
    "situations": MapPreset(
        _budget(selection.BUDGETS[selection.CHOSEN_PRESET], 10_000_000, 12_000_000),
        THETAS,
        10,
        (),
        (),
        first_seed=600,
        rules=(*RULE_METHODS, *SITUATION_RULE_METHODS),
    ),
    "paper_scenario": MapPreset(_budget(MAP_BUDGET, 11_000_000, 13_000_000), THETAS, 10, (), (), first_seed=700),
    # Every kind of run, a few hundred steps each (gradient steps from step 50), for the test suite.
    "tiny": MapPreset(TINY_BUDGET, (PAPER_THETA,), 2, (), ()),
}
#: The situations map's theta 0.1 cell (AdherenceDQN above every rule there) again, on training seeds and episodes
#: that no result used (not the 800-809 and 16_000_000+ kept for a setting chosen at theta 0.5): claims replicate.
#: 2000 test episodes: on 300 the episodes drawn moved the differences from a rule by a standard error of 1.2-1.8.
SCENARIOS["situations_replication"] = dataclasses.replace(
    SCENARIOS["situations"],
    budget=_budget(SCENARIOS["situations"].budget, 18_000_000, 19_000_000, n_test_episodes=2000),
    thetas=(0.1,),
    first_seed=900,
    rule_theta=0.1,
)
#: Each report (its file prefix) and the scenarios it shows.
REPORTS = {
    "scenario_map": ("situations", "paper_scenario"),
    "scenario_map_replication": ("situations_replication",),
    "scenario_map_tiny": ("tiny",),
}


def cache_preset(scenario: str) -> str:
    """The run-cache folder of a scenario (apart from the other benchmarks' presets)."""
    return f"scenario_map_{scenario}"


def report_of(scenario: str) -> str:
    """The report that shows ``scenario``."""
    return next(report for report, scenarios in REPORTS.items() if scenario in scenarios)


def unavailable_reason(scenario: str) -> str | None:
    """Why ``scenario`` cannot run here (its env is not registered, or a zoo file is missing); None if it can."""
    import sb3_adherence  # noqa: F401  (registers the project's envs)

    budget = SCENARIOS[scenario].budget
    if budget.env_id not in gym.registry:
        return f"the env {budget.env_id} is not registered"
    for algo in ("adherence_dqn", "dqn"):
        path = os.path.join(ROOT, "zoo_configs", budget.zoo_set, f"{algo}.yml")
        if not os.path.exists(path):
            return f"there is no {os.path.relpath(path, ROOT)}"
    return None


def available(scenarios: tuple[str, ...]) -> tuple[str, ...]:
    """Those of ``scenarios`` that can run here (:func:`unavailable_reason`)."""
    return tuple(scenario for scenario in scenarios if unavailable_reason(scenario) is None)


def scenario_specs(
    scenario: str, thetas: tuple[float, ...] | None = None, n_seeds: int | None = None, methods: Any = None
) -> list[RunSpec]:
    """The runs of a scenario, or of the part of it given by ``thetas``, ``n_seeds`` and ``methods``."""
    return preset_specs(cache_preset(scenario), SCENARIOS[scenario], thetas, n_seeds, methods)


# ---------------------------------------------------------------------------------------------------- reports


def runs_table(results: list[dict[str, Any]], scenarios: tuple[str, ...]) -> Any:
    """The tidy per-run table of ``scenarios`` with a ``scenario`` column; the driver alone filed under every theta.

    A result belongs to the scenario whose specs have its inputs fingerprint (the scenarios' budgets differ); only
    the scenarios that can run here have results.
    """
    import pandas as pd

    owner = {inputs_fingerprint(spec): name for name in available(scenarios) for spec in scenario_specs(name)}
    frames = []
    for scenario in scenarios:
        own = [result for result in results if owner.get(result["inputs"]) == scenario]
        if own:
            table = tidy_table(own, baseline_thetas=SCENARIOS[scenario].thetas)
            frames.append(table.assign(scenario=scenario)[["scenario", *table.columns]])
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()


def _rule_theta_episodes(results: list[dict[str, Any]], scenario: str, rule: str) -> tuple[Any, list[tuple[int, Any]]]:
    """``rule``'s test episodes and each AdherenceDQN run's (seed, episodes) at the scenario's rule theta (frames)."""
    import pandas as pd

    theta = SCENARIOS[scenario].rule_theta
    own = {inputs_fingerprint(spec) for spec in scenario_specs(scenario, (theta,), methods=(METHOD_A, rule))}
    episodes = {(r["spec"]["method"], r["spec"]["seed"]): pd.DataFrame(r["test"])
                for r in results if r["inputs"] in own and r["spec"]["theta"] == theta}  # fmt: skip
    rule_episodes = next((frame for (method, _), frame in episodes.items() if method == rule), None)
    return rule_episodes, sorted((seed, frame) for (method, seed), frame in episodes.items() if method == METHOD_A)


def _signed(table: Any, parts: Any) -> str:
    """Markdown of ``table`` with its ``parts`` columns as signed numbers."""
    return stats.markdown_table(table.assign(**{part: table[part].map("{:+.2f}".format) for part in parts}))


def difference_sources(results: list[dict[str, Any]], scenario: str, rule: str) -> str:
    """Markdown: where each AdherenceDQN run's test return minus ``rule``'s comes from, at the scenario's rule theta.

    Each episode's difference summed over a part of the test episodes and divided by all of them, so that the parts
    add up to the run's difference: the episodes in which either crashed (a crash ends the episode and costs the
    crash penalty) and the rest; and, in the situations' env, the ego's destination and start lane. Descriptive:
    one set of episodes, a row per training seed.
    """
    import pandas as pd

    rule_episodes, runs = _rule_theta_episodes(results, scenario, rule)
    if rule_episodes is None or not runs:
        return "No run yet."
    situations = None
    if SCENARIOS[scenario].budget.env_id == selection.SITUATIONS_ENV_ID:
        situations = selection.episode_situations({}, len(rule_episodes), SCENARIOS[scenario].budget.test_seed_start)
        situations = situations["destination"].str.replace("straight on", "straight") + " from lane " + \
            situations["start lane"].astype(str)
    rows = []
    for seed, frame in runs:
        difference = frame["return"] - rule_episodes["return"]
        crashed = (frame["crashed"] > 0) | (rule_episodes["crashed"] > 0)
        row = {"training seed": seed, "difference": difference.mean(),
               "episodes with a crash": difference[crashed].sum() / len(difference),
               "the others": difference[~crashed].sum() / len(difference),
               "crashes (AdherenceDQN / rule)": f"{frame['crashed'].sum():.0f} / {rule_episodes['crashed'].sum():.0f}"}
        if situations is not None:
            row |= (difference.groupby(situations).sum() / len(difference)).to_dict()
        rows.append(row)
    table = pd.DataFrame(rows)
    return _signed(table, table.columns.drop(["training seed", "crashes (AdherenceDQN / rule)"]))


def difference_by_term(results: list[dict[str, Any]], scenario: str, rule: str) -> str:
    """Markdown: each AdherenceDQN run's test return minus ``rule``'s, split by reward term (the terms add up to it).

    The mean over the test episodes of each term's difference, at the scenario's rule theta; the terms an env does
    not record are left out. Descriptive: one set of episodes, a row per training seed.
    """
    import pandas as pd

    from sb3_adherence.envs.lane_change.logic import REWARD_TERMS

    rule_episodes, runs = _rule_theta_episodes(results, scenario, rule)
    if rule_episodes is None or not runs:
        return "No run yet."
    # The paper's terms (a crash's penalty in "safety") and the situations' missed-turn detour ("route").
    terms = [term for term in (*REWARD_TERMS, "route") if term in rule_episodes]
    table = pd.DataFrame([{"training seed": seed, "difference": (frame["return"] - rule_episodes["return"]).mean(),
                           **(frame[terms] - rule_episodes[terms]).mean().to_dict()} for seed, frame in runs])
    return _signed(table, ["difference", *terms])


def scenario_section(output_dir: str, scenario: str, runs: Any, results: list[dict[str, Any]]) -> list[str]:
    """Markdown of one scenario (and its figures): the rules against AdherenceDQN at its rule theta, the map, A - B."""
    preset = SCENARIOS[scenario]
    budget, rule_theta = preset.budget, preset.rule_theta
    lines = [
        f"## Scenario `{scenario}`: {budget.env_id}, zoo set `{budget.zoo_set}`",
        "",
    ]
    if (reason := unavailable_reason(scenario)) is not None:
        return [*lines, f"Not run here: {reason}.", ""]
    runs = runs[runs["scenario"] == scenario] if len(runs) else runs
    if not len(runs):
        return [*lines, "No run yet.", ""]
    trained = set(runs.loc[runs["method"].isin((METHOD_A, METHOD_B)), "theta"])
    thetas = tuple(theta for theta in preset.thetas if theta in trained)
    budgets = budget.curve_timesteps
    last_seed = preset.first_seed + preset.n_seeds - 1
    lines += [
        f"{budget.n_timesteps} training steps, training seeds {preset.first_seed}-{last_seed}; learning curves on "
        f"{budget.n_validation_episodes} validation episodes per point (seeds {budget.validation_seed_start}+), "
        f"final models on {budget.n_test_episodes} test episodes (seeds {budget.test_seed_start}+); episodes "
        "averaged within each run, IQM and 95% stratified-bootstrap CIs across training seeds (rliable).",
        "",
        "### Runs present (training seeds per method and theta)",
        "",
        runs_present_table(runs),
        "",
        f"### AdherenceDQN at theta {rule_theta:g} minus each rule that needs no learning (test episodes)",
        "",
        "Each rule's test return (its one run), and AdherenceDQN's per-run test returns minus it: the IQM and the "
        "mean of the differences, each with a 95% CI across AdherenceDQN's training seeds (n).",
        "",
        minus_each_rule_table(runs, METHOD_A, rule_theta),
        "",
    ]
    if best := best_rule(runs, rule_theta):
        situations = budget.env_id == selection.SITUATIONS_ENV_ID
        lines += [
            f"Where each run's difference from the best rule ({best[0]}) comes from: the sum over a part of the test "
            "episodes divided by all of them (the parts add up to the difference): the episodes in which either "
            "crashed and the others"
            + (", and the ego's destination and start lane" if situations else "")
            + ". Descriptive: one set of episodes.",
            "",
            difference_sources(results, scenario, best[0]),
            "",
            "The same differences split by reward term (means over the test episodes; the terms add up to the "
            "difference; a crash's penalty is in safety"
            + (", a missed turn's detour in route" if situations else "")
            + "):",
            "",
            difference_by_term(results, scenario, best[0]),
            "",
        ]
    lines += [
        "### The map: every method at every theta on the test episodes, IQM [95% CI]",
        "",
        method_table(runs),
        "",
        "### AdherenceDQN - Regular DQN: IQM return difference [95% CI], and P(AdherenceDQN > Regular DQN)",
        "",
    ]
    cells = difference_cells(runs, thetas, budgets)
    lines += [difference_table(cells) if cells else "No trained run yet.", ""]
    pooled = stats.pooled_improvement(runs, METHOD_A, METHOD_B, thetas) if len(thetas) > 1 else None
    if pooled is not None:
        lines += [f"P(A > B) on the test episodes over theta in {list(thetas)} at once (rliable's average over tasks "
                  f"of each theta's P(A > B), each theta's seeds resampled on their own): {pooled.format()} "
                  f"(n = {pooled.n} seeds per theta).", ""]  # fmt: skip
    # The adherence map's section, one level down, at every theta with runs (the rules need no trained run).
    present = tuple(theta for theta in preset.thetas if theta in set(runs["theta"]))
    lines += [line.replace("## ", "### ", 1) for line in rules_section(runs, present, budgets[-1])]
    share = episodes_share_section(results, scenario_specs(scenario), preset.thetas, runs)
    lines += ["", *(line.replace("## ", "### ", 1) for line in share)]
    lines += ["", "### Compliance estimate along training (IQM [95% CI] across seeds)", "",
              compliance_estimate_table(runs), ""]  # fmt: skip
    prefix = os.path.join(output_dir, f"scenario_map_{scenario}")
    if cells:
        plot_heatmap(f"{prefix}_heatmap.png", cells, thetas, budgets)
    if thetas:
        plot_learning_curves(f"{prefix}_curves.png", runs, thetas)
    return lines


def write_report(
    output_dir: str, report: str, results: list[dict[str, Any]], run_provenance: dict[str, str], timing: str
) -> str:
    """The tidy CSV, the markdown and the figures of ``report``'s scenarios; return the markdown."""
    scenarios = REPORTS[report]
    runs = runs_table(results, scenarios)
    runs.to_csv(os.path.join(output_dir, f"{report}_runs.csv"), index=False)
    lines = [
        "# Scenario map: AdherenceDQN, Regular DQN, the driver alone and the rules, per scenario",
        "",
        provenance_markdown(run_provenance).rstrip(),
        run_commits_markdown(result["commit"] for result in results),
        "",
        f"Scenarios: {', '.join(f'`{scenario}`' for scenario in scenarios)}. Per-run table: "
        f"[{report}_runs.csv]({report}_runs.csv). {RULES_NOTE}",
        "",
    ]
    for scenario in scenarios:
        lines += scenario_section(output_dir, scenario, runs, results)
    lines += ["## Time", "", timing, ""]
    markdown = "\n".join(lines)
    with open(os.path.join(output_dir, f"{report}.md"), "w") as file:
        file.write(markdown)
    return markdown


def main(argv: list[str] | None = None) -> None:
    """Run (part of) the scenarios' maps and report on every cached run of their report's scenarios."""
    parser = argparse.ArgumentParser(description="The evidence map per scenario, the rules that need no learning too.")
    parser.add_argument("--scenarios", nargs="+", choices=sorted(SCENARIOS), default=None,
                        help="run these scenarios, of one report (default: those of scenario_map that can run here)")
    parser.add_argument("--thetas", type=float, nargs="+", default=None, help="run only these thetas")
    parser.add_argument("--seeds", type=count, default=None, help="run only the first N training seeds")
    parser.add_argument("--methods", nargs="+", default=None, choices=sorted(METHODS), help="run only these methods")
    parser.add_argument("--estimate-only", action="store_true", help="run nothing: report and estimate the time")
    parser.add_argument("--estimate-cores", type=count, default=2, help="cores of the time estimate (default 2)")
    add_run_arguments(parser)
    args = parser.parse_args(argv)
    chosen = args.scenarios or [s for s in REPORTS["scenario_map"] if unavailable_reason(s) is None]
    reports = {report_of(scenario) for scenario in chosen}
    if len(reports) != 1:
        parser.error(f"--scenarios must be of one report, got {chosen} (reports: {REPORTS}).")
    (report,) = reports
    to_run: list[RunSpec] = []
    for scenario in chosen:
        preset = SCENARIOS[scenario]
        if args.thetas is not None and not set(args.thetas) <= set(preset.thetas):
            parser.error(f"--thetas must be among scenario {scenario}'s thetas {preset.thetas}, got {args.thetas}.")
        if (reason := unavailable_reason(scenario)) is not None:
            parser.error(f"scenario {scenario} cannot run here: {reason}. Leave it out of --scenarios.")
        to_run += scenario_specs(scenario, tuple(args.thetas) if args.thetas else None, args.seeds, args.methods)
    whole = [spec for scenario in available(REPORTS[report]) for spec in scenario_specs(scenario)]
    run_and_report(
        args, to_run, whole,
        lambda results, missing: timing_report(results, whole, missing, args.estimate_cores, "whole report"),
        lambda output_dir, results, run_provenance, timing: write_report(
            output_dir, report, results, run_provenance, timing
        ),
        args.estimate_only,
    )  # fmt: skip

if __name__ == "__main__":
    main()
