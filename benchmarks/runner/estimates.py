"""How long a benchmark's runs take: estimated from the measured CPU time of cached runs."""

from __future__ import annotations

from typing import Any

from benchmarks.runner.specs import RunSpec


def estimate_seconds(measured: list[dict[str, Any]], specs: list[RunSpec]) -> float:
    """CPU-seconds of ``specs`` from the CPU time of measured runs per training step and per evaluation episode.

    :raises ValueError: without a measured trained run
    """
    trained = [r for r in measured if r["n_timesteps"] > 0]
    if not trained:
        raise ValueError("No measured trained run to estimate from: run a few (e.g. --preset tiny) first.")
    per_step = sum(r["train_cpu_seconds"] for r in trained) / sum(r["n_timesteps"] for r in trained)
    episodes = [len(r["test"]) + sum(len(p["episodes"]) for p in r["curve"]) for r in measured]
    per_episode = sum(r["cpu_seconds"] - r["train_cpu_seconds"] for r in measured) / sum(episodes)
    total = 0.0
    for spec in specs:
        n_timesteps = 0 if spec.definition.algo is None else spec.budget.n_timesteps or 0
        n_points = 1 if spec.definition.algo is None else len(spec.budget.curve(n_timesteps))
        n_episodes = spec.budget.n_test_episodes + n_points * spec.budget.n_validation_episodes
        total += per_step * n_timesteps + per_episode * n_episodes
    return total


def estimate_text(
    measured: list[dict[str, Any]], full: list[RunSpec], missing: list[RunSpec], cores: int, what: str = "full map"
) -> str:
    """The estimated time of the whole benchmark (``full``) and of the ``missing`` runs, as a sentence."""
    try:
        total, remaining = estimate_seconds(measured, full), estimate_seconds(measured, missing)
    except ValueError as error:
        return str(error)
    return (
        f"Estimated from the CPU time of these runs per training step and per evaluation episode (runs of a few "
        f"hundred steps overstate the cost per step by their setup time): the {what} ({len(full)} runs) "
        f"{total / 3600:.1f} CPU-hours, {total / 3600 / cores:.1f} h wall on {cores} otherwise idle cores; the "
        f"{len(missing)} runs of this preset still missing {remaining / 3600:.2f} CPU-hours."
    )
