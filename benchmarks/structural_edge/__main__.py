"""Run the structural-edge benchmarks (cached as they go) and write their tables and report."""

from __future__ import annotations

import argparse
import os
import time

from benchmarks.runner.cli import add_run_arguments, apply_run_arguments
from benchmarks.runner.executors import run_all
from benchmarks.runner.provenance import provenance, provenance_markdown, run_commits_markdown
from benchmarks.runner.specs import ENV_ID
from benchmarks.structural_edge.presets import PRESETS, offline_specs, transfer_specs
from benchmarks.structural_edge.report import chosen_weight, offline_section, plot_curves, tables, transfer_section


def main(argv: list[str] | None = None) -> None:
    """Run the two benchmarks (cached as they go) and write their tables and report."""
    parser = argparse.ArgumentParser(description="Transfer to a new driver and learning from recorded drives.")
    parser.add_argument("--preset", choices=sorted(PRESETS), default="full")
    add_run_arguments(parser)
    args = parser.parse_args(argv)
    cache_dir, output_dir = apply_run_arguments(args)
    preset = PRESETS[args.preset]
    started = time.perf_counter()
    run_provenance = provenance()

    first = transfer_specs(args.preset) + offline_specs(args.preset, preset.conservative_weights, fine_tune=False)
    results = run_all(first, cache_dir, args.workers, args.executor, args.address, run_provenance)
    _, offline = tables(results, preset)
    weight = chosen_weight(offline, preset)
    results += run_all(offline_specs(args.preset, (weight,), fine_tune=True), cache_dir, args.workers, args.executor,
                       args.address, run_provenance)  # fmt: skip
    run_provenance["wall_seconds"] = f"{time.perf_counter() - started:.0f}"

    transfer, offline = tables(results, preset)
    suffix = "" if args.preset == "full" else f"_{args.preset}"
    os.makedirs(output_dir, exist_ok=True)
    transfer.to_csv(os.path.join(output_dir, f"transfer_runs{suffix}.csv"), index=False)
    offline.to_csv(os.path.join(output_dir, f"offline_runs{suffix}.csv"), index=False)
    plot_curves(os.path.join(output_dir, f"structural_edge{suffix}.png"), transfer, offline, preset)
    cpu_minutes = sum(result["cpu_seconds"] for result in results) / 60
    lines = [
        f"# Structural edge of the executed-action Q on {ENV_ID} (preset `{args.preset}`)",
        "",
        provenance_markdown(run_provenance).rstrip(),
        f"- runs: {len(results)}, {cpu_minutes:.0f} CPU-min in all",
        run_commits_markdown(result.get("commit") for result in results),
        "",
        f"Tuned hyperparameters (`zoo_configs/{preset.budget.zoo_set}/`), {preset.budget.n_timesteps} steps for every "
        f"online training; {preset.n_seeds} training seeds ({preset.first_seed}+) per method; learning curves on "
        f"{preset.budget.n_validation_episodes} validation episodes per point, returns on "
        f"{preset.budget.n_test_episodes} test episodes (seeds {preset.budget.test_seed_start}+) averaged within each "
        "run; IQM [95% stratified-bootstrap CI] across training seeds (rliable). Steps to reach: where the IQM "
        "fine-tuning curve first reaches the from-scratch final IQM (linear between points; 0: already at the "
        "start; 'not reached': not within the budget). Per-run tables: "
        f"[transfer_runs{suffix}.csv](transfer_runs{suffix}.csv), "
        f"[offline_runs{suffix}.csv](offline_runs{suffix}.csv).",
        "",
        *transfer_section(transfer, preset),
        *offline_section(offline, preset, weight),
        f"![curves](structural_edge{suffix}.png)",
        "",
    ]
    markdown = "\n".join(lines)
    with open(os.path.join(output_dir, f"structural_edge{suffix}.md"), "w") as file:
        file.write(markdown)
    print(markdown)
    print(f"Reports in {output_dir}")


if __name__ == "__main__":
    main()
