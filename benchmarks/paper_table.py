"""The paper's comparison (Sun, Bang, Malikopoulos 2025, Table II) on LaneChange-v0, with confidence intervals.

Methods, all with the same training budget and evaluated on the same fixed set of seeded test episodes:

- ``baseline``: the driver alone (it ignores every recommendation);
- ``regular_dqn``: SB3's DQN unchanged, on the same env (partial compliance is noise to it);
- ``full_compliance_dqn``: AdherenceDQN with theta fixed to 1 (Q on executed actions, assumes full compliance);
- ``adherence_dqn_oracle``: AdherenceDQN with theta fixed to the true value;
- ``adherence_dqn``: AdherenceDQN with theta estimated online;
- the recommenders that need no learning (constant and scripted advice,
  ``sb3_adherence.envs.lane_change.recommenders``): one run each at every theta of the table and the sweep, next
  to which every learned result stands.

A theta sweep then compares AdherenceDQN, regular DQN and the baseline at several true compliance levels.
Hyperparameters come from the rl-zoo files in ``zoo_configs/`` (one place for them); learning curves are
measured on validation episodes, never on the test episodes. Statistics (IQM, CIs across training seeds,
measured on validation episodes, never on the test episodes. Statistics (IQM, CIs across training seeds,
probability of improvement) come from ``benchmarks.runner.stats`` (rliable), on the tidy per-run table.

    python -m benchmarks.paper_table --preset quick --output     # < 30 min on 2 cores
    python -m benchmarks.paper_table --preset paper --output     # the paper's budget
    python -m benchmarks.paper_table --preset quick --executor ray --address auto   # on a Ray cluster

Its runs go through the shared runner (``benchmarks.runner``): each run (a
:class:`~benchmarks.runner.specs.RunSpec`) is cached as it finishes under ``<cache dir>/runs/<preset>/`` (a second
call redoes only what is missing) and run in parallel, locally or as Ray tasks.
"""

from __future__ import annotations

import argparse
import os
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from benchmarks.runner import stats
from benchmarks.runner.cli import add_run_arguments, apply_run_arguments
from benchmarks.runner.executors import run_all
from benchmarks.runner.models import zoo_hyperparameters
from benchmarks.runner.plots import plot_iqm_curve, pyplot
from benchmarks.runner.provenance import provenance, provenance_markdown, run_commits_markdown
from benchmarks.runner.rule_comparison import (
    RULES_NOTE,
    against_best_rule,
    best_rule,
    best_rule_text,
    minus_rule,
    rule_scores,
    rules_metric_table,
    rules_table,
)
from benchmarks.runner.specs import (
    ENV_ID,
    METHODS,
    PAPER_THETA,
    RULE_METHODS,
    TINY_OVERRIDES,
    Budget,
    RunSpec,
    driver_alone_specs,
    make_specs,
    rule_specs,
)
from benchmarks.runner.tables import tidy_table


@dataclass(frozen=True)
class Preset:
    """A paper-table benchmark: the budget of each run, seeds and the theta sweep.

    :param budget: what each run does
    :param n_seeds: training seeds per method in the table
    :param sweep_thetas: true compliance levels of the sweep
    :param n_sweep_seeds: training seeds per method and theta in the sweep
    """

    budget: Budget
    n_seeds: int
    sweep_thetas: tuple[float, ...]
    n_sweep_seeds: int


PRESETS = {
    "quick": Preset(Budget("tuned", 20_000, 50, 5, n_curve_points=8), 3, (0.1, 0.3, 0.5, 0.7, 0.9, 1.0), 1),
    "paper": Preset(Budget("paper", None, 100, 10, n_curve_points=20), 5, (0.1, 0.3, 0.5, 0.7, 0.9, 1.0), 3),
    # A few hundred steps of every method for the test suite: from step 50, each takes 350 gradient steps and the
    # methods' policies differ.
    "smoke": Preset(Budget("tuned", 400, 3, 1, n_curve_points=2, overrides=TINY_OVERRIDES), 2, (0.5,), 1),
}

#: The metrics of the table of the rules that need no learning.
RULE_COLUMNS = ("return", "travel_time", "average_speed_kmh", "crashed", "lane_changes")
TABLE_METHODS = ("baseline", "regular_dqn", "full_compliance_dqn", "adherence_dqn_oracle", "adherence_dqn")
SWEEP_METHODS = ("baseline", "regular_dqn", "adherence_dqn")

#: metric -> (label, paper's baseline / regular RL / adherence-aware RL values, or None)
METRICS: dict[str, tuple[str, tuple[float, float, float] | None]] = {
    "average_speed_kmh": ("Average speed (km/h)", (23.47, 29.56, 31.02)),
    "travel_time": ("Travel time (s)", (38.83, 35.05, 34.65)),
    "return": ("Cumulative reward", (265.97, 600.79, 874.9)),
    "speed": ("Speed reward", (476.01, 850.03, 1147.92)),
    "lane_change": ("Unnecessary-changing cost", (-29.50, -22.69, -3.29)),
    "safety": ("Safety cost", (-150.78, -198.62, -179.17)),
    "missed_lane_change": ("Missing-changing cost", (-29.76, -27.95, -23.09)),
    "lane_changes": ("Lane changes", None),
    "crashed": ("Crash rate", None),
}


def paper_table_specs(preset_name: str, sweep: bool = True) -> list[RunSpec]:
    """The runs of a preset: the driver alone, every table method at theta 0.5 and (with ``sweep``) the sweep.

    The rules that need no learning run at theta 0.5 and every theta of the sweep.
    """
    preset = PRESETS[preset_name]
    sweep_thetas = preset.sweep_thetas if sweep else ()
    specs = driver_alone_specs(preset_name, preset.budget) + [
        spec
        for method in TABLE_METHODS
        if method != "baseline"
        for spec in make_specs(preset_name, preset.budget, method, [PAPER_THETA], range(preset.n_seeds))
    ]
    # The driver alone ignores recommendations whatever theta: the table's baseline run serves every theta.
    for method in SWEEP_METHODS[1:]:
        specs += make_specs(preset_name, preset.budget, method, sweep_thetas, range(preset.n_sweep_seeds))
    specs += rule_specs(preset_name, preset.budget, dict.fromkeys((PAPER_THETA, *sweep_thetas)))
    return list(dict.fromkeys(specs))  # the sweep reuses the table's theta = 0.5 runs


def final_scores(runs: Any, metric: str, method: str, theta: float) -> np.ndarray:
    """Per-run values of ``metric`` on the test episodes."""
    return stats.run_scores(runs, metric, method=method, theta=theta, split="test")


def comparisons(runs: Any, methods: tuple[str, ...], theta: float) -> list[str]:
    """Each trained method against the baseline (travel time), Regular DQN and the best rule (return), across seeds."""
    baseline_time = float(np.nanmean(final_scores(runs, "travel_time", "baseline", theta)))
    regular_return = final_scores(runs, "return", "regular_dqn", theta)
    lines = []
    for method in methods:
        if method == "baseline":
            continue
        relative = stats.aggregate(100 * (final_scores(runs, "travel_time", method, theta) / baseline_time - 1))
        lines.append(
            f"- {METHODS[method].label}: travel time {relative.format()} % against the driver alone "
            f"(IQM [95% CI] over {relative.n} training seeds)"
        )
    for method in methods:
        if method in ("baseline", "regular_dqn"):
            continue
        scores = final_scores(runs, "return", method, theta)
        lines.append(
            f"- {METHODS[method].label} against Regular DQN: return IQM difference "
            f"{stats.difference(scores, regular_return).format()}, P(better) "
            f"{stats.probability_of_improvement(scores, regular_return).format()} "
            f"(n = {stats.n_runs(scores)} and {stats.n_runs(regular_return)} seeds)"
        )
    if best := best_rule(runs, theta):
        lines += [f"- {against_best_rule(METHODS[method].label, final_scores(runs, 'return', method, theta), best)}"
                  for method in methods if method != "baseline"]  # fmt: skip
    steps, adherence = stats.run_curves(runs, "return", method="adherence_dqn", theta=theta, split="validation")
    _, regular = stats.run_curves(runs, "return", method="regular_dqn", theta=theta, split="validation")
    if len(steps) >= 2 and len(adherence) and len(regular):
        needed = stats.sample_efficiency(steps, adherence, regular)
        lines.append(
            f"- Sample efficiency (validation curves): AdherenceDQN's IQM reaches Regular DQN's final IQM return "
            f"after {needed.format(0)} steps of {steps[-1]:.0f} (inf: not within the budget); normalized area under "
            f"the curve {stats.aggregate(stats.area_under_curve(steps, adherence)).format()} against "
            f"{stats.aggregate(stats.area_under_curve(steps, regular)).format()}"
        )
    return lines


def write_table(output_dir: str, preset_name: str, runs: Any, run_provenance: dict[str, str]) -> str:
    """Write the markdown and CSV of the paper's table from the tidy per-run table; return the markdown."""
    import pandas as pd

    budget = PRESETS[preset_name].budget
    best = best_rule(runs, PAPER_THETA)
    rules = [rule for rule in RULE_METHODS if len(final_scores(runs, "return", rule, PAPER_THETA))]
    shown = (*TABLE_METHODS, best[0]) if best else TABLE_METHODS
    header = ["Metric", *(METHODS[m].label for m in TABLE_METHODS), *([f"Best rule: {best[0]}"] if best else []),
              "Paper: Baseline", "Paper: Regular RL", "Paper: Adherence RL"]  # fmt: skip
    rows, csv_rows = [], []
    for metric, (label, paper) in METRICS.items():
        cells = []
        for method in dict.fromkeys((*TABLE_METHODS, *rules)):
            scores = final_scores(runs, metric, method, PAPER_THETA)
            iqm, mean = stats.aggregate(scores, "iqm"), stats.aggregate(scores, "mean")
            if method in shown:
                cells.append(iqm.format())
            csv_rows.append({"metric": metric, "method": method, "iqm": iqm.point, "iqm_low": iqm.low,
                             "iqm_high": iqm.high, "mean": mean.point, "mean_low": mean.low, "mean_high": mean.high,
                             "n_runs": iqm.n})  # fmt: skip
        rows.append([label, *cells, *([f"{value:g}" for value in paper] if paper else ["", "", ""])])
    tested = stats.select(runs, split="test", theta=PAPER_THETA)
    trained = tested[tested["method"].isin(TABLE_METHODS[1:])]
    theta_hats = final_scores(runs, "theta_hat", "adherence_dqn", PAPER_THETA)
    n_timesteps = budget.n_timesteps or zoo_hyperparameters(budget.zoo_set, "adherence_dqn")[2]
    seeds = trained.groupby("method")["seed"].nunique()
    lines = [
        f"# Paper table on {ENV_ID} (preset `{preset_name}`)",
        "",
        provenance_markdown(run_provenance).rstrip(),
        f"- training runs: {trained['run_seconds'].sum() / 60:.1f} CPU-min in all",
        run_commits_markdown(tested["commit"]),
        "",
        f"True theta {PAPER_THETA}; {n_timesteps} training steps per run with the `zoo_configs/{budget.zoo_set}/` "
        f"hyperparameters; {int(seeds.min())} training seeds per method; {budget.n_test_episodes} "
        "fixed test episodes, averaged within each run. IQM [95% stratified-bootstrap CI] across training seeds "
        "(rliable); the baseline is one run (the driver alone has no training seed), so it has no CI, nor has the "
        "best rule that needs no learning (the column before the paper's). Travel "
        "times are those of the drives that reached the stop line (crashes are in the crash rate). The paper's "
        "cumulative and speed rewards are shifted by an unstated constant and its reward weights are not given, "
        "so only signs and orderings of the reward rows compare.",
        "",
        "| " + " | ".join(header) + " |",
        "|" + "---|" * len(header),
        *("| " + " | ".join(row) + " |" for row in rows),
        "",
        f"theta_hat at the end of training (estimated): {stats.aggregate(theta_hats).format()}",
        "",
        *comparisons(runs, TABLE_METHODS, PAPER_THETA),
        "",
        f"## Recommenders that need no learning at theta {PAPER_THETA} (test episodes)",
        "",
        RULES_NOTE,
        "",
        rules_metric_table(runs, PAPER_THETA, {metric: METRICS[metric][0] for metric in RULE_COLUMNS}),
        "",
    ]
    markdown = "\n".join(lines)
    with open(os.path.join(output_dir, f"paper_table_{preset_name}.md"), "w") as file:
        file.write(markdown)
    pd.DataFrame(csv_rows).to_csv(os.path.join(output_dir, f"paper_table_{preset_name}.csv"), index=False)
    return markdown


def plot_curves(output_dir: str, preset_name: str, runs: Any, theta: float = PAPER_THETA) -> None:
    """IQM learning curves (validation return; band: 95% bootstrap CI across seeds) and theta_hat."""
    plt = pyplot()
    figure, (returns_axis, theta_axis) = plt.subplots(1, 2, figsize=(12, 4.5))
    for method in TABLE_METHODS:
        if method != "baseline":
            plot_iqm_curve(returns_axis, runs, METHODS[method].label, method=method, theta=theta)
    plot_iqm_curve(theta_axis, runs, "theta_hat, IQM", "theta_hat", method="adherence_dqn", theta=theta)
    baseline = stats.run_scores(runs, "return", method="baseline", theta=theta, split="validation")
    if len(baseline):
        returns_axis.axhline(baseline.mean(), color="gray", linestyle="--", label="Baseline (driver alone)")
    returns_axis.set(xlabel="training steps", ylabel="validation return (IQM across seeds)",
                     title=f"Learning curves at theta = {theta:g} (band: 95% CI)")  # fmt: skip
    returns_axis.legend(fontsize=8)
    theta_axis.axhline(theta, color="gray", linestyle="--", label="true theta")
    theta_axis.set(xlabel="training steps", ylabel="theta_hat", ylim=(0, 1), title="Compliance estimate")
    theta_axis.legend(fontsize=8)
    figure.suptitle(f"{ENV_ID}, preset `{preset_name}`")
    figure.tight_layout()
    figure.savefig(os.path.join(output_dir, f"learning_curves_{preset_name}.png"), dpi=110)
    plt.close(figure)


def write_sweep(output_dir: str, preset_name: str, runs: Any, run_provenance: dict[str, str]) -> str:
    """Markdown, CSV and plot of the theta sweep from the tidy per-run table; return the markdown."""
    import pandas as pd

    preset = PRESETS[preset_name]
    thetas = preset.sweep_thetas
    plot_metrics = {"travel_time": "travel time (s)", "return": "return"}
    lines = [
        f"# Theta sweep on {ENV_ID} (preset `{preset_name}`)",
        "",
        provenance_markdown(run_provenance).rstrip(),
        "",
        f"{preset.n_sweep_seeds} training seed(s) per method and theta; IQM [95% CI] across training seeds (no CI "
        "from a single seed, nor for the baseline, one run of the driver alone whatever theta); test episodes. "
        "Each learned method stands next to the best rule that needs no learning at the same theta (its return, "
        "and the learned method's IQM return minus it).",
        "",
    ]
    header = ["theta", *(f"{METHODS[m].label}: {label}" for m in SWEEP_METHODS for label in plot_metrics.values()),
              "Best rule: return", "AdherenceDQN - best rule, return", "Regular DQN - best rule, return",
              "P(AdherenceDQN > Regular DQN), return"]  # fmt: skip
    rows, csv_rows = [], []
    plt = pyplot()
    figure, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    # Offsets keep the error bars of the three methods apart.
    for offset, method in zip((-0.01, 0.0, 0.01), SWEEP_METHODS, strict=True):
        for axis, metric in zip(axes, plot_metrics, strict=True):
            estimates = [stats.aggregate(final_scores(runs, metric, method, theta)) for theta in thetas]
            points = np.array([e.point for e in estimates])
            errors = np.abs(np.array([[e.low, e.high] for e in estimates]).T - points)
            axis.errorbar(np.array(thetas) + offset, points, yerr=errors, marker="o", capsize=3,
                          label=METHODS[method].label)  # fmt: skip
    bests = {theta: best for theta in thetas if (best := best_rule(runs, theta))}
    for axis, metric in zip(axes, plot_metrics, strict=True):
        best_values = [rule_scores(runs, theta, metric)[best[0]] for theta, best in bests.items()]
        axis.plot(list(bests), best_values, "k--", marker="x", label="best rule without learning (one run)")
    for theta in thetas:
        cells = []
        rules = [rule for rule in RULE_METHODS if len(final_scores(runs, "return", rule, theta))]
        for method in (*SWEEP_METHODS, *rules):
            for metric in plot_metrics:
                estimate = stats.aggregate(final_scores(runs, metric, method, theta))
                if method in SWEEP_METHODS:
                    cells.append(estimate.format())
                csv_rows.append({"theta": theta, "method": method, "metric": metric, "iqm": estimate.point,
                                 "iqm_low": estimate.low, "iqm_high": estimate.high, "n_runs": estimate.n})  # fmt: skip
        if best := bests.get(theta):
            cells += [best_rule_text(best), *(minus_rule(final_scores(runs, "return", method, theta), best[1]).format()
                                              for method in ("adherence_dqn", "regular_dqn"))]  # fmt: skip
        else:
            cells += ["n/a"] * 3
        improvement = stats.probability_of_improvement(
            final_scores(runs, "return", "adherence_dqn", theta), final_scores(runs, "return", "regular_dqn", theta)
        )
        rows.append([f"{theta:g}", *cells, improvement.format()])
    lines += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    lines += ["", "## Recommenders that need no learning: test return at each theta", "", RULES_NOTE, "",
              rules_table(runs, thetas)]  # fmt: skip
    for axis, label in zip(axes, plot_metrics.values(), strict=True):
        axis.set(xlabel="true theta (compliance)", ylabel=f"{label}, IQM across seeds",
                 title=f"{label.capitalize()} on the test episodes")  # fmt: skip
        axis.set_xticks(thetas)
        axis.set_xlim(min(thetas) - 0.1, max(thetas) + 0.1)
        axis.legend(fontsize=8)
    figure.suptitle(f"Theta sweep, preset `{preset_name}` (error bars: 95% CI across {preset.n_sweep_seeds} seed(s))")
    figure.tight_layout()
    figure.savefig(os.path.join(output_dir, f"theta_sweep_{preset_name}.png"), dpi=110)
    plt.close(figure)
    markdown = "\n".join(lines) + "\n"
    with open(os.path.join(output_dir, f"theta_sweep_{preset_name}.md"), "w") as file:
        file.write(markdown)
    pd.DataFrame(csv_rows).to_csv(os.path.join(output_dir, f"theta_sweep_{preset_name}.csv"), index=False)
    return markdown


def main(argv: list[str] | None = None) -> None:
    """Run the benchmark from the command line."""
    parser = argparse.ArgumentParser(description="Reproduce the paper's Table II on LaneChange-v0.")
    parser.add_argument("--preset", choices=sorted(PRESETS), default="quick")
    parser.add_argument("--no-sweep", action="store_true", help="skip the theta sweep")
    add_run_arguments(parser)
    args = parser.parse_args(argv)
    cache_dir, output_dir = apply_run_arguments(args)
    started = time.perf_counter()
    run_provenance = provenance()  # the code that runs is the code at the start

    sweep_thetas = () if args.no_sweep else PRESETS[args.preset].sweep_thetas
    specs = paper_table_specs(args.preset, sweep=not args.no_sweep)
    results = run_all(specs, cache_dir, args.workers, args.executor, args.address, run_provenance)
    run_provenance["wall_seconds"] = f"{time.perf_counter() - started:.0f}"

    os.makedirs(output_dir, exist_ok=True)
    runs = tidy_table(results, baseline_thetas=tuple(dict.fromkeys((PAPER_THETA, *sweep_thetas))))
    runs.to_csv(os.path.join(output_dir, f"paper_table_{args.preset}_runs.csv"), index=False)
    print(write_table(output_dir, args.preset, runs, run_provenance))
    plot_curves(output_dir, args.preset, runs)
    if sweep_thetas:
        print(write_sweep(output_dir, args.preset, runs, run_provenance))
    print(f"Reports in {output_dir}")


if __name__ == "__main__":
    main()
