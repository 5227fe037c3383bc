"""Which network for the recommender: the tuned MLP or ego-attention over the key vehicles, on validation episodes only.

Issue 21 item 4. Both networks train with the tuned hyperparameters (``zoo_configs/tuned/`` against
``zoo_configs/attention/``, which differ only in ``policy_kwargs``: :class:`~sb3_adherence.EgoAttentionExtractor`
instead of the MLP on the flat observation), for AdherenceDQN (estimated theta) and Regular DQN, at theta 0.5 and
the map's budget (40k steps, the map's curve points). No test episode is run:

- the learning curves are on the validation episodes (seeds 2,000,000+, 20 per point, those of the map's curves);
- each final model is also scored on 100 more validation episodes (seeds 2,100,000+, which no benchmark uses for
  anything else; the runner's final evaluation, its "test" slot, is pointed at them and the report calls them
  ``final_validation``).

Next to them, on the same episodes: the driver alone and every recommender that needs no learning (constant and
scripted advice); wall and CPU time per run.

The choice, fixed before any run: ego-attention is the better network if its IQM return on the final-validation
episodes is above the MLP's for both learners; otherwise the MLP stays (it is cheaper, and the committed results
were made with it). The report says whether each difference's 95% CI excludes 0.

    python -m benchmarks.network_choice --output
    python -m benchmarks.network_choice --n-seeds 5 --output   # more seeds: the first three are reused

    python -m benchmarks.network_choice --env-id LaneChangeSituations-v0 --output   # another env (its zoo entries)

Outputs in ``benchmarks/results/``: ``network_choice.md``, ``network_choice_runs.csv`` (the tidy per-run table),
``network_choice_curves.png`` (for another env, ``network_choice_<env id>*``; the run cache's folder is named so too,
so the runs of each env stay apart).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
from typing import Any

import numpy as np

from benchmarks.runner import stats
from benchmarks.runner.cli import add_run_arguments, count, run_and_report
from benchmarks.runner.estimates import estimate_text
from benchmarks.runner.plots import plot_iqm_curve, pyplot
from benchmarks.runner.provenance import provenance_markdown, run_commits_markdown
from benchmarks.runner.rule_comparison import rule_scores
from benchmarks.runner.specs import (
    ENV_ID,
    MAP_BUDGET,
    METHODS,
    PAPER_THETA,
    TINY_BUDGET,
    Budget,
    Method,
    RunSpec,
    driver_alone_specs,
    rule_specs,
)
from benchmarks.runner.tables import tidy_table

#: The seeds of the final models' validation episodes: after the curves' (2,000,000+), used by nothing else.
FINAL_VALIDATION_SEED_START = 2_100_000
#: What the runner files a final evaluation under, and what this report calls it: these episodes are validation.
FINAL_SPLIT = "final_validation"
#: The map's budget (its curves on seeds 2,000,000+) with its final evaluation moved from test to validation episodes.
NETWORK_BUDGET = dataclasses.replace(MAP_BUDGET, test_seed_start=FINAL_VALIDATION_SEED_START)
#: A few hundred steps of every kind of run, for the test suite (on validation episodes too).
TINY_NETWORK_BUDGET = dataclasses.replace(TINY_BUDGET, test_seed_start=FINAL_VALIDATION_SEED_START)
#: Training seeds no earlier result used (the map's are 0-109, the variants' 100-509, the structural edge's 300+).
FIRST_SEED = 700
N_SEEDS = 3
#: network -> learner -> the method; the MLP's are the map's methods (the tuned zoo files).
NETWORKS: dict[str, dict[str, str]] = {
    "MLP": {"AdherenceDQN": "adherence_dqn", "Regular DQN": "regular_dqn"},
    "ego-attention": {"AdherenceDQN": "adherence_dqn_attention", "Regular DQN": "regular_dqn_attention"},
}
ATTENTION_METHODS = {
    "adherence_dqn_attention": Method("AdherenceDQN (estimated theta), ego-attention", "adherence_dqn",
                                      zoo_set="attention"),
    "regular_dqn_attention": Method("Regular DQN, ego-attention", "dqn", zoo_set="attention"),
}  # fmt: skip
#: Every compared method by name (the runner's, and the attention ones defined here).
NETWORK_METHODS = {**METHODS, **ATTENTION_METHODS}
LEARNERS = tuple(NETWORKS["MLP"])


def report_prefix(env_id: str = ENV_ID) -> str:
    """The name of the cache folder and the reports: ``network_choice``, with the env id for another env."""
    return "network_choice" if env_id == ENV_ID else f"network_choice_{env_id}"


#: What the report says about the rules' rows (the runner's note is about test episodes).
RULES_NOTE_FINAL_VALIDATION = (
    "Rules (recommenders that need no learning: constant advice, and the scripted recommenders of the scenario "
    "check) are one deterministic run each, on the same episodes as the learned methods, so their rows have no CI. "
    "The best rule is the one with the highest mean return on the final-validation episodes (chosen on them, which "
    "favours the rules); a learned method minus it is the IQM of its runs' returns minus that rule's, with a 95% CI "
    "across the method's training seeds."
)


def network_specs(budget: Budget = NETWORK_BUDGET, n_seeds: int = N_SEEDS, tiny: bool = False) -> list[RunSpec]:
    """The runs: the driver alone, every rule, then the four learned methods at theta 0.5, seed after seed.

    Seed after seed, so that a call stopped early leaves every method with as many runs as the others (or one fewer).
    """
    preset = report_prefix(budget.env_id) + ("_tiny" if tiny else "")
    specs = driver_alone_specs(preset, budget) + rule_specs(preset, budget, [PAPER_THETA])
    for seed in range(FIRST_SEED, FIRST_SEED + n_seeds):
        specs += [RunSpec(preset, method, PAPER_THETA, seed, budget, NETWORK_METHODS[method])
                  for methods in NETWORKS.values() for method in methods.values()]  # fmt: skip
    return specs


# ---------------------------------------------------------------------------------------------------- reports


def network_runs(results: list[dict[str, Any]]) -> Any:
    """The tidy per-run table, the final evaluation filed as :data:`FINAL_SPLIT` (it holds validation episodes)."""
    runs = tidy_table(results, baseline_thetas=(PAPER_THETA,))
    runs["split"] = runs["split"].replace({"test": FINAL_SPLIT})
    return runs


def final_scores(runs: Any, method: str, metric: str = "return") -> np.ndarray:
    """Per run of ``method``: the episode mean of ``metric`` on the final-validation episodes."""
    return stats.run_scores(runs, metric, method=method, theta=PAPER_THETA, split=FINAL_SPLIT)


def auc_scores(runs: Any, method: str) -> np.ndarray:
    """Per run: the mean validation return over the budget (normalized area under its learning curve)."""
    steps, curves = stats.run_curves(runs, "return", method=method, theta=PAPER_THETA, split="validation")
    return stats.area_under_curve(steps, curves) if len(curves) and len(steps) >= 2 else np.array([])


def _estimate(scores: np.ndarray) -> str:
    """IQM [95% CI] across runs; a single run's value as it is (no CI); ``n/a`` without a run."""
    if stats.n_runs(scores) >= 2:
        return stats.aggregate(scores).format()
    finite = scores[np.isfinite(scores)]
    return f"{finite[0]:.2f} (one run, no CI)" if len(finite) else "n/a"


def method_rows(runs: Any) -> list[dict[str, Any]]:
    """Per network and learner: IQM return [95% CI] (validation AUC, final validation) and time per run."""
    rows = []
    for network, methods in NETWORKS.items():
        for learner, method in methods.items():
            final = final_scores(runs, method)
            rows.append({
                "network": network,
                "learner": learner,
                "n": len(final),
                "validation AUC": _estimate(auc_scores(runs, method)),
                "final validation": _estimate(final),
                "travel time (s)": _estimate(final_scores(runs, method, "travel_time")),
            })  # fmt: skip
    return rows


def time_rows(results: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per network and learner: mean wall and CPU seconds per run, and training CPU time per step.

    Wall time depends on how busy the machine was; CPU time much less so. The runs of both networks ran in the
    same call, interleaved (seed after seed), so they met the same load.
    """
    rows = []
    for network, methods in NETWORKS.items():
        for learner, method in methods.items():
            own = [result for result in results if result["spec"]["method"] == method]
            if own:
                steps = sum(result["n_timesteps"] for result in own)
                rows.append({
                    "network": network,
                    "learner": learner,
                    "runs": len(own),
                    "wall s per run": f"{np.mean([result['seconds'] for result in own]):.0f}",
                    "CPU s per run": f"{np.mean([result['cpu_seconds'] for result in own]):.0f}",
                    "training CPU ms per step": f"{1000 * sum(r['train_cpu_seconds'] for r in own) / steps:.2f}",
                })  # fmt: skip
    return rows


def difference_rows(runs: Any) -> list[dict[str, Any]]:
    """Per learner and measure: ego-attention - MLP (IQM difference [95% CI]) and P(attention > MLP)."""
    rows = []
    for learner in LEARNERS:
        attention, mlp = NETWORKS["ego-attention"][learner], NETWORKS["MLP"][learner]
        for measure, scores in (("final validation", final_scores), ("validation AUC", auc_scores)):
            a, b = scores(runs, attention), scores(runs, mlp)
            row = {"learner": learner, "measure": measure, "n (attention/MLP)": f"{len(a)}/{len(b)}"}
            if stats.n_runs(a) >= 2 and stats.n_runs(b) >= 2:
                row |= stats.comparison_columns(
                    {"difference": stats.difference(a, b), "improvement": stats.probability_of_improvement(a, b)},
                    "IQM attention - MLP",
                )
            rows.append(row)
    return rows


def network_choice(runs: Any) -> str:
    """The pre-registered choice: ``ego-attention`` if its final-validation IQM beats the MLP's for both learners."""
    better = []
    for learner in LEARNERS:
        a, b = (final_scores(runs, NETWORKS[network][learner]) for network in ("ego-attention", "MLP"))
        if stats.n_runs(a) < 2 or stats.n_runs(b) < 2:
            return "undecided (fewer than 2 runs of a method)"
        better.append(stats.iqm(a) > stats.iqm(b))
    return "ego-attention" if all(better) else "MLP"


def rules_rows(runs: Any) -> list[dict[str, Any]]:
    """Each rule's and the driver alone's mean return on the curves' and the final validation episodes."""
    curve, final = (rule_scores(runs, PAPER_THETA, split=split) for split in ("validation", FINAL_SPLIT))
    rows = [{"rule": METHODS[rule].label, "validation (curve episodes)": f"{curve[rule]:.2f}",
             "final validation": f"{final[rule]:.2f}"} for rule in final]  # fmt: skip
    alone = {split: stats.run_scores(runs, "return", method="baseline", theta=PAPER_THETA, split=split)
             for split in ("validation", FINAL_SPLIT)}  # fmt: skip
    if all(len(values) for values in alone.values()):
        rows.append({"rule": "the driver alone", "validation (curve episodes)": f"{alone['validation'][0]:.2f}",
                     "final validation": f"{alone[FINAL_SPLIT][0]:.2f}"})  # fmt: skip
    return rows


def best_rule_line(runs: Any) -> str:
    """The best rule on the final-validation episodes, and each learned method's IQM minus it."""
    scores = rule_scores(runs, PAPER_THETA, split=FINAL_SPLIT)
    if not scores:
        return "No rule run yet."
    best = max(scores, key=scores.get)
    lines = [f"Best rule on the final-validation episodes: {best} ({scores[best]:.2f})."]
    for network, methods in NETWORKS.items():
        for learner, method in methods.items():
            final = final_scores(runs, method)
            if stats.n_runs(final) >= 2:
                difference = stats.aggregate(final - scores[best])
                verdict = "excludes" if difference.excludes(0.0) else "includes"
                lines.append(f"- {learner}, {network} - {best}: {difference.format()} (CI {verdict} 0)")
    return "\n".join(lines)


def plot_curves(path: str, runs: Any) -> None:
    """IQM validation curves of the four methods (band: 95% CI across seeds), the best rule and the driver alone."""
    plt = pyplot()
    figure, axis = plt.subplots(figsize=(7, 4.5))
    for network, style in (("MLP", "-"), ("ego-attention", "--")):
        for learner, method in NETWORKS[network].items():
            plot_iqm_curve(axis, runs, f"{learner}, {network}", style={"linestyle": style}, method=method,
                           theta=PAPER_THETA)  # fmt: skip
    rules = rule_scores(runs, PAPER_THETA, split="validation")
    if rules:
        best = max(rules, key=rules.get)
        axis.axhline(rules[best], color="black", linestyle=":", label=f"best rule: {best}")
    alone = stats.run_scores(runs, "return", method="baseline", theta=PAPER_THETA, split="validation")
    if len(alone):
        axis.axhline(alone[0], color="gray", linestyle="--", label="the driver alone")
    axis.set(title=f"MLP vs ego-attention, theta = {PAPER_THETA:g} (validation episodes)", xlabel="training steps",
             ylabel="validation return (IQM)")  # fmt: skip
    axis.legend(fontsize=7)
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)


def write_report(output_dir: str, results: list[dict[str, Any]], run_provenance: dict[str, str], timing: str,
                 budget: Budget = NETWORK_BUDGET) -> str:  # fmt: skip
    """The tidy CSV, the markdown and the curves; return the markdown."""
    import pandas as pd

    runs = network_runs(results)
    prefix = report_prefix(budget.env_id)
    runs.to_csv(os.path.join(output_dir, f"{prefix}_runs.csv"), index=False)
    seeds = sorted({int(seed) for seed in runs[runs["method"].isin(ATTENTION_METHODS)]["seed"]})
    lines = [
        f"# Network choice on {budget.env_id}: the tuned MLP against ego-attention (validation episodes only)",
        "",
        provenance_markdown(run_provenance).rstrip(),
        run_commits_markdown(result["commit"] for result in results),
        "",
        f"Theta {PAPER_THETA:g}, the tuned hyperparameters (`zoo_configs/tuned/` against `zoo_configs/attention/`, "
        f"which differ only in policy_kwargs), {budget.n_timesteps} training steps, training seeds {seeds}. "
        f"Learning curves on {budget.n_validation_episodes} validation episodes per point (seeds "
        f"{budget.validation_seed_start}+); each final model on {budget.n_test_episodes} more validation episodes "
        f"(seeds {budget.test_seed_start}+, `{FINAL_SPLIT}`). No test episode was run. Episodes averaged within each "
        "run; IQM and 95% stratified-bootstrap CIs across training seeds (rliable). AUC: each run's mean validation "
        f"return over the budget. Per-run table: [{prefix}_runs.csv]({prefix}_runs.csv).",
        "",
        "## Every method: IQM return [95% CI]",
        "",
        stats.markdown_table(pd.DataFrame(method_rows(runs))),
        "",
        "## Ego-attention - MLP",
        "",
        stats.markdown_table(pd.DataFrame(difference_rows(runs))),
        "",
        f"**Choice by the pre-registered rule** (module docstring): {network_choice(runs)}",
        "",
        "## Rules and the driver alone, on the same episodes",
        "",
        stats.markdown_table(pd.DataFrame(rules_rows(runs))) if rules_rows(runs) else "No rule run yet.",
        "",
        best_rule_line(runs),
        "",
        RULES_NOTE_FINAL_VALIDATION,
        "",
        "## Time",
        "",
        stats.markdown_table(pd.DataFrame(time_rows(results))) if time_rows(results) else "No learned run yet.",
        "",
        timing,
        "",
    ]  # fmt: skip
    plot_curves(os.path.join(output_dir, f"{prefix}_curves.png"), runs)
    markdown = "\n".join(lines)
    with open(os.path.join(output_dir, f"{prefix}.md"), "w") as file:
        file.write(markdown)
    return markdown


def main(argv: list[str] | None = None) -> None:
    """Run the comparison from the command line (cached as it goes) and report on its runs."""
    parser = argparse.ArgumentParser(description="The tuned MLP against ego-attention, on validation episodes.")
    parser.add_argument("--n-seeds", type=count, default=N_SEEDS, help="training seeds per method (%(default)s)")
    parser.add_argument("--env-id", default=ENV_ID,
                        help="the registered env (its entry in the zoo files; default %(default)s)")  # fmt: skip
    parser.add_argument("--tiny", action="store_true", help="a few hundred steps per run (for the test suite)")
    parser.add_argument("--estimate-only", action="store_true", help="run nothing: report and estimate the time")
    add_run_arguments(parser)
    args = parser.parse_args(argv)
    budget = dataclasses.replace(TINY_NETWORK_BUDGET if args.tiny else NETWORK_BUDGET, env_id=args.env_id)
    specs = network_specs(budget, args.n_seeds, args.tiny)
    run_and_report(
        args, specs, specs,
        lambda results, missing: estimate_text(results, specs, missing, args.workers, what="comparison"),
        lambda output_dir, results, run_provenance, timing: write_report(
            output_dir, results, run_provenance, timing, budget
        ),
        args.estimate_only,
    )  # fmt: skip


if __name__ == "__main__":
    main()
