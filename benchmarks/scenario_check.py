"""Check that LaneChange-v0 leaves room for a recommender: the baseline human is slow, good advice helps.

Runs seeded episodes with recommendations ignored (theta = 0, the baseline alone) and with a few scripted
recommenders at theta = 0.5, prints the paper's table columns and queueing figures (written to ``--output``
only when given).

Usage: ``python -m benchmarks.scenario_check [--episodes 50] [--seed-start 0] [--baseline paper] [--output F]``
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

import sb3_adherence  # noqa: F401  (registers LaneChange-v0)
from benchmarks.runner.provenance import provenance_markdown, write_report
from sb3_adherence.envs.lane_change.recommenders import RECOMMENDERS, Recommender, rule_policy
from sb3_adherence.evaluation import EPISODE_METRICS, LANE_CHANGE_ENV_ID, run_driver_alone, run_episodes

SLOW_SPEED = 10.0 / 3.6  # a vehicle slower than this counts as queued [m/s]
FINAL_KEYS = (*EPISODE_METRICS, "missed_route")
#: Columns of the table: (name, key of the episode dicts of :func:`run_episodes`).
COLUMNS = (
    ("average_speed_kmh", "average_speed_kmh"),
    ("travel_time_s", "travel_time"),
    ("reward", "return"),
    ("speed", "speed"),
    ("lane_change", "lane_change"),
    ("safety", "safety"),
    ("missed_lane_change", "missed_lane_change"),
    ("lane_changes", "lane_changes"),
    ("crash_rate", "crashed"),
    ("missed_route_rate", "missed_route"),
    ("timeout_rate", "truncated"),
    ("queued_vehicles", "queued_vehicles"),
)


def queued_vehicles(env: gym.Env) -> float:
    """Number of other vehicles slower than :data:`SLOW_SPEED`."""
    return float(np.count_nonzero(env.unwrapped.snapshot().speeds[1:] < SLOW_SPEED))


def figures(recommender: Recommender | None, theta: float, seeds: range, baseline: str) -> dict[str, float]:
    """Mean episode figures of one recommender (None: the driver alone), with 95% CIs of the main ones.

    :param recommender: snapshot, layout -> recommended action, read from the env's own state and layout
    :param theta: the human's compliance
    :param seeds: one episode per seed
    :param baseline: the human's baseline name
    :return: averaged figures
    """
    options = {"final_keys": FINAL_KEYS, "step_metrics": {"queued_vehicles": queued_vehicles}}
    if recommender is None:
        episodes = run_driver_alone({"baseline": baseline}, seeds, **options)
    else:
        env = gym.make(LANE_CHANGE_ENV_ID, theta=theta, baseline=baseline)
        episodes = run_episodes(rule_policy(recommender, env), env, seeds, **options)
    # nanmean: a drive that crashed or timed out has no travel time.
    row = {name: float(np.nanmean([episode[key] for episode in episodes])) for name, key in COLUMNS}
    for name, key in (("travel_time_ci95", "travel_time"), ("average_speed_ci95", "average_speed_kmh")):
        # 95% normal-approximation half-width of the mean (the episodes are independent seeds).
        values = np.array([episode[key] for episode in episodes])
        values = values[np.isfinite(values)]
        row[name] = 1.96 * float(np.std(values, ddof=1)) / np.sqrt(len(values))
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--seed-start", type=int, default=0, help="episodes use seeds seed_start, seed_start + 1, ...")
    parser.add_argument("--baseline", default="paper")
    parser.add_argument(
        "--output", type=Path, help="also write the report there (e.g. benchmarks/results/scenario_check.md)"
    )
    args = parser.parse_args()

    start = time.perf_counter()
    seeds = range(args.seed_start, args.seed_start + args.episodes)
    results = {"baseline only (theta=0)": figures(None, 0.0, seeds, args.baseline)}
    for name, recommender in RECOMMENDERS.items():
        results[f"{name} (theta=0.5)"] = figures(recommender, 0.5, seeds, args.baseline)
    elapsed = time.perf_counter() - start

    base_time = results["baseline only (theta=0)"]["travel_time_s"]
    columns = list(next(iter(results.values())))
    lines = ["| run | " + " | ".join(columns) + " | travel-time gain |", "|---" * (len(columns) + 2) + "|"]
    for name, row in results.items():
        gain = 100.0 * (base_time - row["travel_time_s"]) / base_time
        lines.append(f"| {name} | " + " | ".join(f"{row[c]:.2f}" for c in columns) + f" | {gain:.1f}% |")
    best = min((n for n in results if "theta=0.5" in n), key=lambda n: results[n]["travel_time_s"])
    best_gain = 100.0 * (base_time - results[best]["travel_time_s"]) / base_time
    base = results["baseline only (theta=0)"]
    verdict = (
        f"Baseline average speed {base['average_speed_kmh']:.1f} km/h (limit 55); best recommender '{best}' "
        f"cuts the travel time by {best_gain:.1f}% (needs >= 10%): {'PASS' if best_gain >= 10.0 else 'FAIL'}."
    )
    report = "\n".join(
        [
            "# LaneChange-v0 scenario check",
            "",
            provenance_markdown().rstrip(),
            f"- {args.episodes} episodes per row (seeds {seeds.start}..{seeds.stop - 1}, the same for every row), "
            f"baseline '{args.baseline}', {elapsed:.0f} s",
            "- queued_vehicles: mean number of other vehicles slower than 10 km/h, per step",
            "",
            *lines,
            "",
            verdict,
            "",
        ]
    )
    write_report(args.output, report)


if __name__ == "__main__":
    main()
