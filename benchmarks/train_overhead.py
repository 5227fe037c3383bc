"""Overhead of AdherenceDQN.train over DQN.train: time per gradient step on the same data, side by side.

Both algorithms get identical replay data (a LaneChange-sized observation, 3 actions) and identical networks;
gradient steps are timed in alternating blocks so that machine noise hits both alike, and the ratio of medians
is reported. Target: ratio <= 1.10.

    python benchmarks/train_overhead.py [--rounds 15] [--block 200] [--batch-size 32]
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np
import torch as th
from stable_baselines3 import DQN

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from common import provenance_markdown, write_report  # noqa: E402

from sb3_adherence import AdherenceDQN  # noqa: E402
from sb3_adherence.tabular import FiniteMDPEnv  # noqa: E402

OBS_DIM, N_ACTIONS, N_TRANSITIONS = 20, 3, 20_000


def build(algorithm_class: type, net_arch: list[int], batch_size: int) -> DQN:
    # Only the spaces matter here: a finite MDP with OBS_DIM states has a one-hot observation of that size.
    env = FiniteMDPEnv(np.zeros((OBS_DIM, N_ACTIONS, OBS_DIM)), np.zeros((OBS_DIM, N_ACTIONS)))
    model = algorithm_class(
        "MlpPolicy",
        env,
        buffer_size=N_TRANSITIONS,
        batch_size=batch_size,
        policy_kwargs={"net_arch": net_arch},
        seed=0,
        device="cpu",
    )
    model._setup_learn(total_timesteps=1)
    return model


def fill(adherence: AdherenceDQN, dqn: DQN, rng: np.random.Generator) -> None:
    for _ in range(N_TRANSITIONS):
        observation, next_observation = rng.uniform(-1, 1, (2, 1, OBS_DIM)).astype(np.float32)
        recommended, baseline, executed, next_baseline = rng.integers(N_ACTIONS, size=4)
        probs = rng.dirichlet(np.ones(N_ACTIONS))
        reward, done = np.array([rng.normal()]), np.array([rng.random() < 0.03])
        info = {
            "recommended_action": recommended,
            "baseline_action": baseline,
            "executed_action": executed,
            "next_baseline_action": next_baseline,
            "next_baseline_probs": probs,
        }
        adherence.replay_buffer.add(observation, next_observation, np.array([recommended]), reward, done, [info])
        dqn.replay_buffer.add(observation, next_observation, np.array([executed]), reward, done, [info])


def seconds_per_step(model: DQN, block: int, batch_size: int) -> float:
    start = time.perf_counter()
    model.train(gradient_steps=block, batch_size=batch_size)
    return (time.perf_counter() - start) / block


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=15)
    parser.add_argument("--block", type=int, default=200, help="gradient steps per timed block")
    parser.add_argument("--batch-size", type=int, default=32)
    parser.add_argument("--net-arch", type=int, nargs="+", default=[128])
    parser.add_argument("--output", default="benchmarks/results/train_overhead.md")
    args = parser.parse_args()
    th.set_num_threads(1)

    rng = np.random.default_rng(0)
    dqn = build(DQN, args.net_arch, args.batch_size)
    results = {}
    for label, options in (("expected", None), ("sampled", "sampled")):
        adherence = build(AdherenceDQN, args.net_arch, args.batch_size)
        adherence.baseline_target = options
        dqn.replay_buffer.reset()
        fill(adherence, dqn, rng)
        for model in (adherence, dqn):  # warm-up
            seconds_per_step(model, args.block, args.batch_size)
        times = {"AdherenceDQN": [], "DQN": []}
        for round_index in range(args.rounds):
            order = [("AdherenceDQN", adherence), ("DQN", dqn)]
            for name, model in order if round_index % 2 == 0 else order[::-1]:
                times[name].append(seconds_per_step(model, args.block, args.batch_size))
        medians = {name: float(np.median(values)) for name, values in times.items()}
        results[label] = (medians, medians["AdherenceDQN"] / medians["DQN"])

    lines = [
        "# AdherenceDQN.train overhead against DQN.train",
        "",
        provenance_markdown(),
        f"Batch {args.batch_size}, MLP {args.net_arch}, observation {OBS_DIM}, {N_ACTIONS} actions, one torch "
        f"thread; {args.rounds} alternating rounds of {args.block} gradient steps; medians.",
        "",
        "| baseline target | AdherenceDQN (ms/step) | DQN (ms/step) | ratio |",
        "|---|---|---|---|",
    ]
    for label, (medians, ratio) in results.items():
        lines.append(f"| {label} | {medians['AdherenceDQN'] * 1e3:.3f} | {medians['DQN'] * 1e3:.3f} | {ratio:.3f} |")
    write_report(args.output, "\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
