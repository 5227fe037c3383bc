"""Speed of LaneChange-v0: single env against highway-fast-v0, the batched vector env, and training end to end.

Measured in one run, pinned to one core: decisions/s of one LaneChange-v0 and steps/s of highway-fast-v0
(random actions), their ratio; each both per wall-clock second and per CPU second of this process
(``time.process_time``), the latter less sensitive to the other processes of a shared machine; decisions/s of
``gym.make_vec("LaneChange-v0", N, "vector_entry_point")`` for N = 1, 4, 16, 64; the numba compile time of a
cold first step and the cached one; AdherenceDQN training steps/s with the tuned zoo file on this env and, with
``--before-python``, on another checkout's env (e.g. main's, run by its own interpreter in a subprocess,
alternating with this one). Prints a markdown report; writes it only to ``--output``.

Usage: ``python -m benchmarks.env_speed [--steps 3000] [--train-steps 3000] [--before-python PY] [--output F]``
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

from benchmarks.runner.paths import ROOT
from benchmarks.runner.provenance import provenance_markdown, write_report

ZOO_FILE = Path(ROOT) / "zoo_configs" / "tuned" / "adherence_dqn.yml"
BATCH_SIZES = (1, 4, 16, 64)
# A cold first step, timed in a fresh interpreter with an empty numba cache (or the default, warm, cache).
FIRST_STEP = (
    "import time; t = time.perf_counter(); import gymnasium as gym, sb3_adherence;"
    "env = gym.make('LaneChange-v0'); env.reset(seed=0); env.step(1); print(time.perf_counter() - t)"
)


def single_env_speed(env: gym.Env, steps: int) -> tuple[float, float]:
    """Steps per wall-clock second and per CPU second of ``steps`` random-action steps (resetting at episode ends)."""
    env.reset(seed=0)
    env.action_space.seed(0)
    start, start_cpu = time.perf_counter(), time.process_time()
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            env.reset()
    return steps / (time.perf_counter() - start), steps / (time.process_time() - start_cpu)


def batched_speed(num_envs: int, decisions: int) -> tuple[float, float]:
    """Decisions (sub-env steps) per wall-clock and per CPU second of the batched vector env, random actions."""
    import sb3_adherence  # noqa: F401  (registers LaneChange-v0)

    venv = gym.make_vec("LaneChange-v0", num_envs=num_envs, vectorization_mode="vector_entry_point")
    venv.reset(seed=0)
    rng = np.random.default_rng(0)
    n_steps = max(decisions // num_envs, 10)
    for _ in range(3):  # compiled and warm
        venv.step(rng.integers(0, 3, size=num_envs))
    start, start_cpu = time.perf_counter(), time.process_time()
    for _ in range(n_steps):
        venv.step(rng.integers(0, 3, size=num_envs))
    return n_steps * num_envs / (time.perf_counter() - start), n_steps * num_envs / (time.process_time() - start_cpu)


def training_speed(zoo_file: str, train_steps: int) -> float:
    """AdherenceDQN.learn steps/s with a zoo file's hyperparameters on LaneChange-v0 (one torch thread)."""
    import torch as th

    from sb3_adherence import AdherenceDQN
    from sb3_adherence.zoo_config import read_zoo_hyperparameters

    th.set_num_threads(1)
    kwargs, env_kwargs, _ = read_zoo_hyperparameters(zoo_file, "LaneChange-v0")
    model = AdherenceDQN("MlpPolicy", gym.make("LaneChange-v0", **env_kwargs), seed=0, device="cpu", **kwargs)
    start = time.perf_counter()
    model.learn(train_steps)
    return train_steps / (time.perf_counter() - start)


def training_speed_in(python: str, train_steps: int) -> float:
    """:func:`training_speed` run by another interpreter (another checkout's code), in a subprocess."""
    command = [python, "-m", "benchmarks.env_speed", "--train-only", "--train-steps", str(train_steps)]
    result = subprocess.run(command, capture_output=True, text=True, check=True, cwd=ROOT)
    return float(json.loads(result.stdout.strip().splitlines()[-1])["train_steps_per_s"])


def first_step_seconds(cold: bool) -> float:
    """Import, make, reset and one step in a fresh interpreter, with an empty numba cache when ``cold``."""
    env = dict(os.environ)
    with tempfile.TemporaryDirectory() as cache:
        if cold:
            env["NUMBA_CACHE_DIR"] = cache
        result = subprocess.run([sys.executable, "-c", FIRST_STEP], capture_output=True, text=True, check=True, env=env)
    return float(result.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=3000, help="LaneChange-v0 decisions per measurement")
    parser.add_argument("--highway-steps", type=int, default=150)
    parser.add_argument("--train-steps", type=int, default=3000, help="AdherenceDQN.learn steps (0: skip)")
    parser.add_argument("--before-python", help="interpreter of the checkout to compare training speed with")
    parser.add_argument("--repeats", type=int, default=2, help="alternating repeats of the training measurements")
    parser.add_argument("--train-only", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--output", type=Path, help="also write the report there (benchmarks/results/env_speed.md)")
    args = parser.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})  # one core, as in a single-env training run
    if args.train_only:
        print(json.dumps({"train_steps_per_s": training_speed(str(ZOO_FILE), args.train_steps)}))
        return

    import highway_env  # noqa: F401  (registers highway-fast-v0)

    from sb3_adherence.envs.lane_change import LaneChangeEnv

    cold, warm = first_step_seconds(cold=True), first_step_seconds(cold=False)
    lane_change = LaneChangeEnv()
    single_env_speed(lane_change, 50)  # compiled and warm
    lane_steps = single_env_speed(lane_change, args.steps)
    highway_steps = single_env_speed(gym.make("highway-fast-v0").unwrapped, args.highway_steps)
    batched = {n: batched_speed(n, args.steps) for n in BATCH_SIZES}
    ratio = [lane / highway for lane, highway in zip(lane_steps, highway_steps, strict=True)]
    rows = [
        "| measurement | per wall-clock second | per CPU second |",
        "|---|---|---|",
        "| LaneChange-v0, one env: decisions/s | {:.0f} | {:.0f} |".format(*lane_steps),
        "| highway-fast-v0: steps/s | {:.1f} | {:.1f} |".format(*highway_steps),
        "| ratio (LaneChange-v0 / highway-fast-v0) | {:.0f}x | {:.0f}x |".format(*ratio),
        *(f"| vector env, N = {n}: decisions/s | {wall:.0f} | {cpu:.0f} |" for n, (wall, cpu) in batched.items()),
        f"| first step in a fresh process, empty numba cache (compile) | {cold:.1f} s | |",
        f"| first step in a fresh process, numba cache warm | {warm:.1f} s | |",
    ]
    if args.train_steps:
        after, before = [], []
        for _ in range(args.repeats):
            after.append(training_speed_in(sys.executable, args.train_steps))
            if args.before_python:
                before.append(training_speed_in(args.before_python, args.train_steps))
        rows.append(f"| AdherenceDQN.learn, tuned zoo file, this env: steps/s | {np.median(after):.0f} | |")
        if before:
            before_row = "| AdherenceDQN.learn, tuned zoo file, before (`--before-python`): steps/s"
            rows.append(f"{before_row} | {np.median(before):.0f} | |")
            rows.append(f"| training speed-up (after / before) | {np.median(after) / np.median(before):.2f}x | |")
    report = "\n".join(
        [
            "# Environment speed",
            "",
            provenance_markdown().rstrip(),
            f"- pinned to one core; {args.steps} decisions per LaneChange-v0 measurement, random actions; "
            f"AdherenceDQN: {args.train_steps} learn() steps (learning_starts from the zoo file), median of "
            f"{args.repeats} alternating subprocess runs"
            + (f", before = `{args.before_python}`" if args.before_python else ""),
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
