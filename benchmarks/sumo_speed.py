"""Speed of LaneChangeSumo-v0 next to LaneChange-v0 and highway-fast-v0, measured in one run.

Decisions/s with random recommendations (resets included): one env of each in this process pinned to one core
(per wall-clock and per CPU second, the latter less sensitive to a shared machine's load; libsumo runs in this
process, so its time is this process's CPU time), their ratios to highway-fast-v0; and SB3's ``SubprocVecEnv`` of
2 LaneChangeSumo-v0 envs (one libsumo each) per wall-clock second, unpinned. Rounds alternate so that the machine's
load drifts through all of them alike; medians are reported. Prints a markdown report; writes it only to
``--output``.

Usage: ``python -m benchmarks.sumo_speed [--steps 2000] [--rounds 3] [--output F]``
"""

from __future__ import annotations

import argparse
import os
import time

import gymnasium as gym
import numpy as np

from benchmarks.env_speed import single_env_speed
from benchmarks.runner.provenance import provenance_markdown, write_report

SUMO_ENV_ID = "LaneChangeSumo-v0"


def subprocess_speed(n_envs: int, steps: int) -> float:
    """Decisions (sub-env steps) per wall-clock second of a ``SubprocVecEnv`` of ``n_envs`` LaneChangeSumo-v0."""
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import SubprocVecEnv

    # "module:id" makes each subprocess import the package that registers the env.
    venv = make_vec_env(f"sb3_adherence:{SUMO_ENV_ID}", n_envs=n_envs, seed=0, vec_env_cls=SubprocVecEnv)
    venv.reset()
    rng = np.random.default_rng(0)
    for _ in range(5):  # the subprocesses started and warm
        venv.step(rng.integers(0, 3, size=n_envs))
    n_steps = max(steps // n_envs, 10)
    start = time.perf_counter()
    for _ in range(n_steps):
        venv.step(rng.integers(0, 3, size=n_envs))
    seconds = time.perf_counter() - start
    venv.close()
    return n_steps * n_envs / seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2000, help="decisions per measurement of a project env")
    parser.add_argument("--highway-steps", type=int, default=150)
    parser.add_argument("--rounds", type=int, default=3, help="alternating rounds (medians reported)")
    parser.add_argument("--output", help="also write the report there (benchmarks/results/sumo_speed.md)")
    args = parser.parse_args()
    import highway_env  # noqa: F401  (registers highway-fast-v0)

    import sb3_adherence  # noqa: F401  (registers the project's envs)

    affinity = os.sched_getaffinity(0) if hasattr(os, "sched_setaffinity") else None
    envs = {
        SUMO_ENV_ID: (gym.make(SUMO_ENV_ID).unwrapped, args.steps),
        "LaneChange-v0": (gym.make("LaneChange-v0").unwrapped, args.steps),
        "highway-fast-v0": (gym.make("highway-fast-v0").unwrapped, args.highway_steps),
    }
    for env, _ in envs.values():
        single_env_speed(env, 20)  # compiled and warm
    measured: dict[str, list[tuple[float, float]]] = {name: [] for name in envs}
    subprocesses: list[float] = []
    for _ in range(args.rounds):
        if affinity is not None:
            os.sched_setaffinity(0, {min(affinity)})  # one core, as in a single-env training run
        for name, (env, steps) in envs.items():
            measured[name].append(single_env_speed(env, steps))
        if affinity is not None:
            os.sched_setaffinity(0, affinity)
        subprocesses.append(subprocess_speed(2, args.steps))
    medians = {name: np.median(np.array(values), axis=0) for name, values in measured.items()}
    highway = medians["highway-fast-v0"]
    rows = ["| env | decisions/s per wall-clock second | per CPU second | ratio to highway-fast-v0 (wall, CPU) |",
            "|---|---|---|---|"]  # fmt: skip
    for name, (wall, cpu) in medians.items():
        rows.append(f"| {name}, one env, one core | {wall:.0f} | {cpu:.0f} | {wall / highway[0]:.1f}x, "
                    f"{cpu / highway[1]:.1f}x |")  # fmt: skip
    rows.append(f"| {SUMO_ENV_ID}, SubprocVecEnv of 2 | {np.median(subprocesses):.0f} | | |")
    report = "\n".join(
        [
            "# Speed of LaneChangeSumo-v0",
            "",
            provenance_markdown().rstrip(),
            f"- random recommendations, resets included; {args.steps} decisions per measurement of a project env, "
            f"{args.highway_steps} of highway-fast-v0; median of {args.rounds} alternating rounds",
            # The machine is shared: absolute figures scale with its load, ratios within the run much less.
            f"- load average (1, 5, 15 min) at the end: {', '.join(f'{load:.1f}' for load in os.getloadavg())}",
            "",
            *rows,
            "",
        ]
    )
    write_report(args.output, report)


if __name__ == "__main__":
    main()
