"""Where adherence-awareness pays: a theta x budget map of AdherenceDQN against a regular DQN, over training seeds.

At each true compliance theta, AdherenceDQN (theta estimated online, from the default ``initial_theta`` 0.5) and
SB3's DQN train with ``zoo_configs/tuned/``; each run's learning curve is evaluated on validation episodes at
several step counts (the budgets), and the final model on the fixed test episodes. The driver alone (one run,
it ignores recommendations whatever theta) is the baseline; the recommenders that need no learning (constant and
scripted advice) are one run each at every theta, on the same episodes, and every result stands next to the best of
them. At theta 0.3 and 0.5 both also train with the
paper's hyperparameters (``zoo_configs/paper/``, at the map's budget); at theta 0.5 AdherenceDQN also starts its
estimate at 0.9, away from the truth. The runs go through the shared runner (``benchmarks.runner``: its cache
and executors).

    python -m benchmarks.adherence_map --thetas 0.1 0.3 --seeds 10      # fill part of the map (cached as it goes)
    python -m benchmarks.adherence_map --output                        # the whole map, reports committed
    python -m benchmarks.adherence_map --executor ray --address auto   # as Ray tasks on a cluster

Every call reports on all the runs of the preset found in the cache, so the map can be filled over several
sessions; it prints how long the missing runs take, estimated from the measured per-run times.

Outputs (``<prefix>`` is ``adherence_map`` for the full preset, ``adherence_map_<preset>`` otherwise): the tidy
per-run table ``<prefix>_runs.csv`` (one row per theta, method, seed, step count and split, with the commit,
command and machine of each run), ``<prefix>.md`` (summary tables), ``<prefix>_heatmap.png`` (IQM return
difference, theta x budget, cells whose 95% CI excludes 0 marked), ``<prefix>_sample_efficiency.png``,
``<prefix>_profiles.png`` (performance profiles on the test episodes) and ``<prefix>_curves.png`` (IQM learning
curves and theta_hat along training, per theta).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
from typing import Any

from benchmarks.runner import stats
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
    plot_profiles,
    plot_sample_efficiency,
    preset_specs,
    rules_section,
    runs_present_table,
    sample_efficiency_cell,
    sample_efficiency_table,
    timing_report,
)
from benchmarks.runner.provenance import provenance_markdown, run_commits_markdown
from benchmarks.runner.specs import ENV_ID, MAP_BUDGET, METHODS, TINY_BUDGET, RunSpec
from benchmarks.runner.tables import tidy_table

#: Ranges of theta over which P(A > B) is also reported as one estimate: low compliance, where theory says
#: adherence-awareness pays most, and high compliance short of 1 (at 1 the two methods are one algorithm).
POOLED_RANGES = {"theta <= 0.3": (0.1, 0.2, 0.3), "0.7 <= theta <= 0.9": (0.7, 0.9)}


MAP_PRESETS = {
    # Training seeds and test episodes that no earlier result used (the paper table: seeds 0-2, test episodes
    # 3_000_000+), so that the map replicates rather than re-reads what was seen.
    "full": MapPreset(
        MAP_BUDGET,
        (0.1, 0.2, 0.3, 0.5, 0.7, 0.9, 1.0),
        10,
        (0.3, 0.5),
        (0.5,),
        first_seed=100,
    ),
    # The sample-efficiency question at low compliance with 100 validation episodes per curve point instead of 20:
    # the same training seeds as `full` (so the same training runs) and its test episodes.
    "dense_validation": MapPreset(
        dataclasses.replace(MAP_BUDGET, n_validation_episodes=100),
        (0.1, 0.3),
        10,
        (),
        (),
        first_seed=100,
    ),
    # Every kind of run, a few hundred steps each (with gradient steps from step 50), for the test suite.
    "tiny": MapPreset(
        TINY_BUDGET,
        (0.3, 1.0),
        2,
        (0.3,),
        (0.3,),
    ),
}


def map_specs(
    preset_name: str, thetas: tuple[float, ...] | None = None, n_seeds: int | None = None, methods: Any = None
) -> list[RunSpec]:
    """The runs of a map preset, or of the part of it given by ``thetas``, ``n_seeds`` and ``methods``."""
    return preset_specs(preset_name, MAP_PRESETS[preset_name], thetas, n_seeds, methods)


# ---------------------------------------------------------------------------------------------------- reports


def write_report(
    output_dir: str, preset_name: str, results: list[dict[str, Any]], run_provenance: dict[str, str], timing: str
) -> str:
    """The tidy CSV, the summary markdown and the figures of the map; return the markdown."""
    preset = MAP_PRESETS[preset_name]
    budgets = preset.budget.curve_timesteps
    prefix = "adherence_map" if preset_name == "full" else f"adherence_map_{preset_name}"
    trained_thetas = {r["spec"]["theta"] for r in results if METHODS[r["spec"]["method"]].algo is not None}
    present_thetas = tuple(theta for theta in preset.thetas if theta in trained_thetas)
    runs = tidy_table(results, baseline_thetas=present_thetas)
    runs.to_csv(os.path.join(output_dir, f"{prefix}_runs.csv"), index=False)
    lines = [
        f"# Adherence map on {ENV_ID} (preset `{preset_name}`)",
        "",
        provenance_markdown(run_provenance).rstrip(),
        run_commits_markdown(result["commit"] for result in results),
        "",
        f"Tuned hyperparameters (`zoo_configs/{preset.budget.zoo_set}/`), {preset.budget.n_timesteps} training steps; "
        f"learning curves on {preset.budget.n_validation_episodes} validation episodes per point, final models on "
        f"{preset.budget.n_test_episodes} test episodes; episodes averaged within each run, IQM and 95% "
        "stratified-bootstrap CIs across training seeds (rliable). Per-run table: "
        f"[{prefix}_runs.csv]({prefix}_runs.csv).",
        "",
        "## Runs present (training seeds per method and theta)",
        "",
        runs_present_table(runs),
        "",
        "## AdherenceDQN - Regular DQN: IQM return difference [95% CI], and P(AdherenceDQN > Regular DQN)",
        "",
    ]
    cells = difference_cells(runs, present_thetas, budgets)
    lines += [difference_table(cells), ""]
    pooled = {name: estimate for name, thetas in POOLED_RANGES.items()
              if (estimate := stats.pooled_improvement(runs, METHOD_A, METHOD_B, thetas)) is not None}  # fmt: skip
    if pooled:
        lines += [
            "P(A > B) on the test episodes over a range of theta at once (rliable's average over tasks of each "
            "theta's P(A > B); the bootstrap resamples each theta's seeds on their own):",
            "",
            *(f"- {name}: {estimate.format()} (n = {estimate.n} seeds per theta)" for name, estimate in pooled.items()),
            "",
        ]
    lines += [*rules_section(runs, present_thetas, budgets[-1]), ""]
    lines += [*episodes_share_section(results, map_specs(preset_name), present_thetas, runs), ""]
    efficiency = {theta: e for theta in present_thetas if (e := sample_efficiency_cell(runs, theta)) is not None}
    lines += [
        "## Sample efficiency (validation curves)",
        "",
        "Steps AdherenceDQN's IQM curve needs to reach Regular DQN's final IQM return (linear between evaluation "
        "points; inf: not within the budget in part of the bootstrap), and the normalized area under each curve "
        "(mean validation return over the budget).",
        "",
        sample_efficiency_table(efficiency),
        "",
        "## Every method on the test episodes (final budget): IQM return [95% CI]",
        "",
        method_table(runs),
        "",
        "## Compliance estimate along training (IQM [95% CI] across seeds)",
        "",
        compliance_estimate_table(runs),
        "",
        "## Time",
        "",
        timing,
        "",
    ]
    if cells:
        plot_heatmap(os.path.join(output_dir, f"{prefix}_heatmap.png"), cells, present_thetas, budgets)
    if present_thetas:
        plot_profiles(os.path.join(output_dir, f"{prefix}_profiles.png"), runs, present_thetas)
        plot_learning_curves(os.path.join(output_dir, f"{prefix}_curves.png"), runs, present_thetas)
    if efficiency:
        plot_sample_efficiency(os.path.join(output_dir, f"{prefix}_sample_efficiency.png"), efficiency)
    markdown = "\n".join(lines)
    with open(os.path.join(output_dir, f"{prefix}.md"), "w") as file:
        file.write(markdown)
    return markdown


def main(argv: list[str] | None = None) -> None:
    """Run (part of) the map from the command line and report on every cached run of the preset."""
    parser = argparse.ArgumentParser(description="Theta x budget map of AdherenceDQN against a regular DQN.")
    parser.add_argument("--preset", choices=sorted(MAP_PRESETS), default="full")
    parser.add_argument("--thetas", type=float, nargs="+", default=None, help="run only these thetas of the preset")
    parser.add_argument("--seeds", type=count, default=None, help="run only the preset's first N training seeds")
    parser.add_argument("--methods", nargs="+", default=None, choices=sorted(METHODS), help="run only these methods")
    parser.add_argument("--estimate-only", action="store_true", help="run nothing: report and estimate the time")
    parser.add_argument("--full-map-cores", type=count, default=2, help="cores of the time estimate (default 2)")
    add_run_arguments(parser)
    args = parser.parse_args(argv)
    preset = MAP_PRESETS[args.preset]
    if args.thetas is not None and not set(args.thetas) <= set(preset.thetas):
        parser.error(f"--thetas must be among the preset's thetas {preset.thetas}, got {args.thetas}.")
    to_run = map_specs(args.preset, tuple(args.thetas) if args.thetas else None, args.seeds, args.methods)
    all_specs = list(dict.fromkeys(map_specs(args.preset) + to_run))
    run_and_report(
        args, to_run, all_specs,
        lambda results, missing: timing_report(results, map_specs("full"), missing, args.full_map_cores),
        lambda output_dir, results, run_provenance, timing: write_report(
            output_dir, args.preset, results, run_provenance, timing
        ),
        args.estimate_only,
    )  # fmt: skip


if __name__ == "__main__":
    main()
