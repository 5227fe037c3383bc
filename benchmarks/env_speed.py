"""Speed of LaneChange-v0 against highway-fast-v0, side by side on one core.

Prints simulated seconds per wall-clock second and env steps per second of both (random actions, several
episodes), their ratio, and writes benchmarks/results/env_speed.md.

Usage: ``python benchmarks/env_speed.py [--steps 600] [--profile]``
"""

from __future__ import annotations

import argparse
import cProfile
import os
import pstats
import sys
import time
from pathlib import Path

import gymnasium as gym
import highway_env  # noqa: F401  (registers highway-fast-v0)

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from common import provenance_markdown, write_report  # noqa: E402

import sb3_adherence.envs.lane_change  # noqa: F401  (the module under test)
from sb3_adherence.envs.lane_change import LaneChangeEnv


def measure(env: gym.Env, steps: int, seconds_per_step: float) -> tuple[float, float]:
    """Run ``steps`` random-action steps (resetting at episode ends) and time them.

    :param env: the environment
    :param steps: number of steps
    :param seconds_per_step: simulated time of one step [s]
    :return: (steps per second, simulated seconds per second)
    """
    env.reset(seed=0)
    env.action_space.seed(0)
    start = time.perf_counter()
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            env.reset()
    elapsed = time.perf_counter() - start
    return steps / elapsed, steps * seconds_per_step / elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=600)
    parser.add_argument("--profile", action="store_true", help="print a cProfile of LaneChange-v0")
    parser.add_argument("--output", type=Path, default=Path(__file__).parent / "results" / "env_speed.md")
    args = parser.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})  # one core, as in a single-env training run

    lane_change = LaneChangeEnv()
    lane_change_step_s = 1.0 / lane_change.config["policy_frequency"]
    highway = gym.make("highway-fast-v0").unwrapped
    highway_step_s = 1.0 / highway.config["policy_frequency"]

    lane_steps, lane_sim = measure(lane_change, args.steps, lane_change_step_s)
    highway_steps, highway_sim = measure(highway, max(args.steps // 4, 50), highway_step_s)
    if args.profile:
        profiler = cProfile.Profile()
        profiler.runcall(measure, lane_change, args.steps, lane_change_step_s)
        pstats.Stats(profiler).sort_stats("cumulative").print_stats(15)

    report = "\n".join(
        [
            "# Environment speed",
            "",
            provenance_markdown().rstrip(),
            "- both envs measured one after the other in this one process, pinned to one core",
            "",
            "| env | steps/s | simulated s per s | simulated s per step |",
            "|---|---|---|---|",
            f"| LaneChange-v0 | {lane_steps:.0f} | {lane_sim:.0f} | {lane_change_step_s:g} |",
            f"| highway-fast-v0 | {highway_steps:.0f} | {highway_sim:.0f} | {highway_step_s:g} |",
            "",
            f"Ratio of steps/s (LaneChange-v0 / highway-fast-v0): {lane_steps / highway_steps:.1f}x",
            "",
        ]
    )
    write_report(args.output, report)


if __name__ == "__main__":
    main()
