"""Algorithm variants where the map says adherence-awareness should pay more: chosen on validation, then replicated.

The adherence map (``benchmarks.adherence_map``) shows AdherenceDQN ahead of Regular DQN at low compliance at the final
budget, but not the small-budget lead theory predicts. Two changes are tried, each against its regular-DQN
counterpart at equal budgets (the map's zoo files and 40k steps):

- **double Q** for both methods (``AdherenceDQNVariant(double_q=True)`` against ``DoubleDQN``, ``variants.py``);
- **informative exploration** for AdherenceDQN (``AdherenceDQNVariant(exploration="informative")``: a random
  recommendation is never the human's own choice, which it would execute anyway), against Regular DQN.

Stages (``--stage``):

- ``selection``: theta 0.2 and 0.3, the map's first 5 training seeds, the map's 20 validation episodes per curve
  point. The plain pair's runs ARE the map's (same inputs, read from its cache). The rule, fixed before any
  variant ran: a variant is chosen if the IQM of its pair difference in validation AUC (the mean validation
  return over the budget) beats the plain pair's at both thetas; of several, the largest mean over the two thetas.
  Only validation episodes are reported.
- ``replication``: the chosen variant, its counterpart and the plain pair on 10 training seeds (500-509), 50
  validation episodes per curve point and 300 test episodes, none of which any earlier result used, at theta 0.1
  too (the map's theta 0.1 test gain did not carry over to another 100 episodes). The selection chose no
  variant (``algorithm_variants_selection.md``), so it replicates the plain pair: the map's claim at theta <= 0.3
  on fresh seeds and three times the test episodes.

Every stage also reports the driver alone on its own episodes (one run, the map's for the selection), which says
how hard those episodes are without recommendations, and every method against the best recommender that needs no
learning (constant and scripted advice, one run each at each theta, the map's for the selection) on the stage's
episodes: the selection's on the validation episodes, the replication's on the test episodes.

    python -m benchmarks.algorithm_variants --stage selection --output
    python -m benchmarks.algorithm_variants --stage replication --output

Outputs: ``algorithm_variants_<stage>.md``, ``algorithm_variants_<stage>_runs.csv`` (the tidy per-run table) and
``algorithm_variants_<stage>_curves.png`` in ``benchmarks/results/``.
"""

from __future__ import annotations

import argparse
import os
from dataclasses import dataclass
from typing import Any

import numpy as np

from benchmarks.runner import stats
from benchmarks.runner.cli import add_run_arguments, run_and_report
from benchmarks.runner.estimates import estimate_text
from benchmarks.runner.plots import plot_iqm_curve, pyplot
from benchmarks.runner.provenance import provenance_markdown, run_commits_markdown
from benchmarks.runner.rule_comparison import RULES_NOTE, best_rule, best_rule_text, minus_rule, rules_table
from benchmarks.runner.specs import (
    ENV_ID,
    MAP_BUDGET,
    METHODS,
    TINY_BUDGET,
    Budget,
    RunSpec,
    driver_alone_specs,
    make_specs,
    rule_specs,
)
from benchmarks.runner.tables import tidy_table

#: name -> (AdherenceDQN method, its regular-DQN counterpart); "plain" is the map's pair.
PAIRS = {
    "plain": ("adherence_dqn", "regular_dqn"),
    "double Q": ("adherence_dqn_double", "regular_dqn_double"),
    "informative exploration": ("adherence_dqn_informative_exploration", "regular_dqn"),
}
#: The pairs the replication runs: the plain pair and the selection's choice (none was chosen).
REPLICATED_PAIRS = ("plain",)


@dataclass(frozen=True)
class Stage:
    """What a stage runs.

    :param budget: what each run does
    :param thetas: true compliance levels
    :param first_seed: the training seeds are ``first_seed .. first_seed + n_seeds - 1``
    :param n_seeds: training seeds per method and theta
    :param pairs: the compared pairs (keys of :data:`PAIRS`)
    :param split: the episodes the report shows: ``validation`` only (selection) or also ``test``
    :param shared_preset: the cache folder of the plain pair's runs when they are another benchmark's (None: own)
    """

    budget: Budget
    thetas: tuple[float, ...]
    first_seed: int
    n_seeds: int
    pairs: tuple[str, ...]
    split: str
    shared_preset: str | None = None


STAGES = {
    "selection": Stage(MAP_BUDGET, (0.2, 0.3), 100, 5, tuple(PAIRS), "validation", shared_preset="full"),
    "replication": Stage(
        Budget(
            "tuned",
            MAP_BUDGET.n_timesteps,
            300,
            50,
            curve_timesteps=MAP_BUDGET.curve_timesteps,
            test_seed_start=8_000_000,
            validation_seed_start=9_000_000,
        ),
        (0.1, 0.2, 0.3),
        500,
        10,
        REPLICATED_PAIRS,
        "test",
    ),  # fmt: skip
    # Every kind of run, a few hundred steps each, for the test suite.
    "tiny": Stage(TINY_BUDGET, (0.3,), 0, 2, tuple(PAIRS), "test"),
}


def stage_specs(stage_name: str) -> list[RunSpec]:
    """The runs of a stage: the driver alone, each pair's methods at each theta and seed (shared ones once), the rules.

    The driver alone and the rules are the plain pair's benchmark's runs where the stage shares its runs.
    """
    stage = STAGES[stage_name]
    seeds = range(stage.first_seed, stage.first_seed + stage.n_seeds)
    methods = dict.fromkeys(method for pair in stage.pairs for method in PAIRS[pair])
    own = f"algorithm_variants_{stage_name}"
    specs = driver_alone_specs(stage.shared_preset or own, stage.budget)
    for method in methods:
        shared = stage.shared_preset is not None and method in PAIRS["plain"]
        specs += make_specs(stage.shared_preset if shared else own, stage.budget, method, stage.thetas, seeds)
    return specs + rule_specs(stage.shared_preset or own, stage.budget, stage.thetas)


# ---------------------------------------------------------------------------------------------------- reports


def _auc(runs: Any, method: str, theta: float) -> np.ndarray:
    """Each run's mean validation return over the budget (normalized area under its learning curve)."""
    steps, curves = stats.run_curves(runs, "return", method=method, theta=theta, split="validation")
    return stats.area_under_curve(steps, curves) if len(curves) and len(steps) >= 2 else np.array([])


def _scores(runs: Any, measure: str, method: str, theta: float, budget: int) -> np.ndarray:
    if measure == "AUC":
        return _auc(runs, method, theta)
    split = "test" if measure == "test" else "validation"
    return stats.run_scores(runs, "return", method=method, theta=theta, split=split, timesteps=budget)


def pair_rows(runs: Any, stage: Stage) -> list[dict[str, Any]]:
    """Per pair, theta and measure: A - B (IQM difference [95% CI]) and P(A > B)."""
    budget = stage.budget.curve_timesteps[-1]
    measures = ("AUC", "final validation", *(("test",) if stage.split == "test" else ()))
    rows = []
    for pair in stage.pairs:
        method_a, method_b = PAIRS[pair]
        for theta in stage.thetas:
            for measure in measures:
                a, b = (_scores(runs, measure, m, theta, budget) for m in (method_a, method_b))
                row = {"pair": pair, "theta": theta, "measure": measure, "n (A/B)": f"{len(a)}/{len(b)}"}
                if len(a) >= 2 and len(b) >= 2:
                    row["difference"] = stats.difference(a, b)
                    row["improvement"] = stats.probability_of_improvement(a, b)
                rows.append(row)
    return rows


def selection_choice(rows: list[dict[str, Any]], thetas: tuple[float, ...]) -> str:
    """The pre-registered rule: the pair whose AUC difference beats the plain pair's at every theta, or ``none``.

    Of several such pairs, the one with the largest mean difference over the thetas.
    """
    auc = {(r["pair"], r["theta"]): r["difference"].point for r in rows if r["measure"] == "AUC" and "difference" in r}
    better = {
        pair: float(np.mean([auc[(pair, t)] for t in thetas]))
        for pair in {pair for pair, _ in auc} - {"plain"}
        if all((pair, t) in auc and (("plain", t) in auc) and auc[(pair, t)] > auc[("plain", t)] for t in thetas)
    }
    return max(better, key=better.get) if better else "none"


def method_rows(runs: Any, stage: Stage) -> list[dict[str, Any]]:
    """Every method's own IQM return [95% CI] per theta: validation AUC and final point, and test if shown."""
    budget = stage.budget.curve_timesteps[-1]
    rows = []
    for method in dict.fromkeys(m for pair in stage.pairs for m in PAIRS[pair]):
        for theta in stage.thetas:
            auc = _auc(runs, method, theta)
            final = _scores(runs, "final validation", method, theta, budget)
            row = {
                "method": METHODS[method].label,
                "theta": f"{theta:g}",
                "n": len(final),
                "validation AUC": stats.aggregate(auc).format() if len(auc) >= 2 else "n/a",
                f"validation at {budget / 1000:g}k": stats.aggregate(final).format() if len(final) >= 2 else "n/a",
            }
            if stage.split == "test":
                test = _scores(runs, "test", method, theta, budget)
                row["test"] = stats.aggregate(test).format() if len(test) >= 2 else "n/a"
                travel = stats.run_scores(runs, "travel_time", method=method, theta=theta, split="test")
                row["test travel time (s)"] = stats.aggregate(travel).format() if len(travel) >= 2 else "n/a"
            rows.append(row)  # fmt: skip
    return rows


def sample_efficiency_rows(runs: Any, stage: Stage) -> list[dict[str, Any]]:
    """Per pair and theta: the steps A's IQM validation curve needs to reach B's final IQM, over the budget."""
    rows = []
    for pair in stage.pairs:
        method_a, method_b = PAIRS[pair]
        for theta in stage.thetas:
            steps, curves_a = stats.run_curves(runs, "return", method=method_a, theta=theta, split="validation")
            _, curves_b = stats.run_curves(runs, "return", method=method_b, theta=theta, split="validation")
            if min(len(curves_a), len(curves_b)) >= 2 and len(steps) >= 2:
                needed = stats.sample_efficiency(steps, curves_a, curves_b)
                ratio = stats.Estimate(*(v / steps[-1] for v in (needed.point, needed.low, needed.high)), needed.n)
                rows.append({"pair": pair, "theta": f"{theta:g}", "steps needed / budget": ratio.format()})
    return rows


def driver_alone_text(runs: Any, stage: Stage) -> str:
    """The driver alone's episode means on each split shown: how hard these episodes are without recommendations."""
    n_episodes = {"validation": stage.budget.n_validation_episodes, "test": stage.budget.n_test_episodes}
    parts = []
    for split in ("validation", "test") if stage.split == "test" else ("validation",):
        where = {"method": "baseline", "theta": stage.thetas[0], "split": split}
        returns, travel_times = (stats.run_scores(runs, metric, **where) for metric in ("return", "travel_time"))
        if len(returns):
            parts.append(f"return {returns[0]:.2f}, travel time {travel_times[0]:.2f} s on the {n_episodes[split]} "
                         f"{split} episodes")  # fmt: skip
    if not parts:
        return "The driver alone: not run yet."
    return ("The driver alone (one run: it ignores every recommendation, so it has no training seed and no CI): "
            + "; ".join(parts) + ".")  # fmt: skip


def rules_rows(runs: Any, stage: Stage) -> list[dict[str, Any]]:
    """Per theta: the best rule on the stage's episodes, and each method's final score minus it (IQM [95% CI])."""
    budget = stage.budget.curve_timesteps[-1]
    measure = "test" if stage.split == "test" else "final validation"
    rows = []
    for theta in stage.thetas:
        if best := best_rule(runs, theta, stage.split):
            row = {"theta": f"{theta:g}", "best rule": best_rule_text(best)}
            for method in dict.fromkeys(m for pair in stage.pairs for m in PAIRS[pair]):
                scores = _scores(runs, measure, method, theta, budget)
                difference = minus_rule(scores, best[1]).format() if len(scores) else "n/a"
                row[f"{METHODS[method].label} - best rule"] = difference
            rows.append(row)
    return rows


def plot_curves(path: str, runs: Any, stage: Stage) -> None:
    """IQM validation curves of every method, per theta (band: 95% CI across seeds)."""
    plt = pyplot()
    figure, axes = plt.subplots(1, len(stage.thetas), figsize=(5.5 * len(stage.thetas), 4.2), squeeze=False)
    for axis, theta in zip(axes[0], stage.thetas, strict=True):
        for method in dict.fromkeys(m for pair in stage.pairs for m in PAIRS[pair]):
            plot_iqm_curve(axis, runs, METHODS[method].label, method=method, theta=theta)
        driver_alone = stats.run_scores(runs, "return", method="baseline", theta=theta, split="validation")
        if len(driver_alone):
            axis.axhline(driver_alone.mean(), color="gray", linestyle="--", label="the driver alone")
        axis.set(title=f"theta = {theta:g}", xlabel="training steps", ylabel="validation return (IQM)")
        axis.legend(fontsize=7)
    figure.suptitle("Algorithm variants: learning curves (band: 95% CI across seeds)")
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)


def write_report(output_dir: str, stage_name: str, results: list[dict[str, Any]], run_provenance: dict[str, str],
                 timing: str) -> str:  # fmt: skip
    """The tidy CSV, the markdown and the curves of a stage; return the markdown."""
    import pandas as pd

    stage = STAGES[stage_name]
    prefix = f"algorithm_variants_{stage_name}"
    runs = tidy_table(results, baseline_thetas=stage.thetas)
    if stage.split == "validation":
        runs = runs[runs["split"] == "validation"]  # the selection never looks at test episodes
    runs.to_csv(os.path.join(output_dir, f"{prefix}_runs.csv"), index=False)
    pairs = pair_rows(runs, stage)
    table = [{**{k: v for k, v in row.items() if k not in ("difference", "improvement")},
              **stats.comparison_columns(row, "IQM A - B")} for row in pairs]  # fmt: skip
    lines = [
        f"# Algorithm variants on {ENV_ID}, stage `{stage_name}`",
        "",
        provenance_markdown(run_provenance).rstrip(),
        run_commits_markdown(result["commit"] for result in results),
        "",
        f"Tuned hyperparameters, {stage.budget.n_timesteps} training steps, thetas {list(stage.thetas)}, training "
        f"seeds {stage.first_seed}-{stage.first_seed + stage.n_seeds - 1}; learning curves on "
        f"{stage.budget.n_validation_episodes} validation episodes per point "
        f"(seeds {stage.budget.validation_seed_start}+)"
        + (f", final models on {stage.budget.n_test_episodes} test episodes (seeds {stage.budget.test_seed_start}+)"
           if stage.split == "test" else "; test episodes not shown (selection)")
        + ". Episodes averaged within each run; IQM and 95% stratified-bootstrap CIs across training seeds "
        f"(rliable). AUC: each run's mean validation return over the budget. Per-run table: [{prefix}_runs.csv]"
        f"({prefix}_runs.csv).",
        "",
        "## Pairs: A (AdherenceDQN variant) - B (its regular-DQN counterpart)",
        "",
        *(f"- {name}: A = {METHODS[PAIRS[name][0]].label}, B = {METHODS[PAIRS[name][1]].label}"
          for name in stage.pairs),
        "",
        stats.markdown_table(pd.DataFrame(table)),
        "",
    ]  # fmt: skip
    pooled = {pair: estimate for pair in stage.pairs if stage.split == "test" and len(stage.thetas) > 1
              and (estimate := stats.pooled_improvement(runs, *PAIRS[pair], stage.thetas)) is not None}  # fmt: skip
    if pooled:
        lines += [
            f"P(A > B) on the test episodes over theta in {list(stage.thetas)} at once (as in the map: rliable's "
            "average over tasks of each theta's P(A > B), each theta's seeds resampled on their own):",
            "",
            *(f"- {pair}: {estimate.format()} (n = {estimate.n} seeds per theta)" for pair, estimate in pooled.items()),
            "",
        ]
    if stage_name == "selection":
        choice = selection_choice(pairs, stage.thetas)
        lines += [f"**Choice by the pre-registered rule** (module docstring): {choice}", ""]
    efficiency = sample_efficiency_rows(runs, stage)
    lines += [
        "## Every method: IQM return [95% CI]",
        "",
        stats.markdown_table(pd.DataFrame(method_rows(runs, stage))),
        "",
        driver_alone_text(runs, stage),
        "",
        f"## Against the best recommender that needs no learning ({stage.split} episodes)",
        "",
        RULES_NOTE.replace("these test episodes", f"these {stage.split} episodes"),
        f"Here each method's {'test' if stage.split == 'test' else 'final validation'} return "
        f"({stage.budget.curve_timesteps[-1] / 1000:g}k steps) minus the best rule's on the same episodes.",
        "",
        stats.markdown_table(pd.DataFrame(rules)) if (rules := rules_rows(runs, stage)) else "No rule run yet.",
        "",
        f"Every rule's {stage.split} return:",
        "",
        rules_table(runs, stage.thetas, stage.split),
        "",
        "## Sample efficiency: steps A's IQM validation curve needs to reach B's final IQM, over the budget",
        "",
        stats.markdown_table(pd.DataFrame(efficiency)) if efficiency else "Not enough runs yet.",
        "",
        "## Time",
        "",
        timing,
        "",
    ]  # fmt: skip
    plot_curves(os.path.join(output_dir, f"{prefix}_curves.png"), runs, stage)
    markdown = "\n".join(lines)
    with open(os.path.join(output_dir, f"{prefix}.md"), "w") as file:
        file.write(markdown)
    return markdown


def main(argv: list[str] | None = None) -> None:
    """Run a stage from the command line (cached as it goes) and report on its runs."""
    parser = argparse.ArgumentParser(description="AdherenceDQN variants against their regular-DQN counterparts.")
    parser.add_argument("--stage", choices=sorted(STAGES), default="selection")
    parser.add_argument("--estimate-only", action="store_true", help="run nothing: report and estimate the time")
    add_run_arguments(parser)
    args = parser.parse_args(argv)
    specs = stage_specs(args.stage)
    run_and_report(
        args, specs, specs,
        lambda results, missing: estimate_text(results, specs, missing, args.workers, what="stage"),
        lambda output_dir, results, run_provenance, timing: write_report(
            output_dir, args.stage, results, run_provenance, timing
        ),
        args.estimate_only,
    )  # fmt: skip


if __name__ == "__main__":
    main()
