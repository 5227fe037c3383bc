"""Overhead of AdherenceDQN over DQN: ``train()`` per gradient step, and ``learn()`` per env step on a fast env.

``train()``: both algorithms get identical replay data (a LaneChange-sized observation, 3 actions) and identical
networks. ``learn()``: both learn, with the same hyperparameters, on the same fast env (a random finite MDP with
a LaneChange-sized one-hot observation) with a simulated human in the loop (``HumanComplianceWrapper``), so that
the env costs both the same and the ratio shows the algorithm's own cost (the per-step info parsing, the
estimator, the target). Both are timed in alternating blocks so that machine noise hits both alike, by the CPU
time of this single-threaded process (wall time on shared cores mostly measures the other processes); the ratio
of medians is reported. Target: ratio <= 1.10.

    python -m benchmarks.train_overhead [--rounds 15] [--block 200] [--learn-rounds 9] [--learn-block 2000]
    python -m benchmarks.train_overhead --output benchmarks/results/train_overhead.md   # the committed figures

The report is printed; it is written to a file only with ``--output``.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
import torch as th
from stable_baselines3 import DQN

from benchmarks.runner.provenance import provenance_markdown, write_report
from sb3_adherence import AdherenceDQN, HumanComplianceWrapper
from sb3_adherence.tabular import FiniteMDPEnv

OBS_DIM, N_ACTIONS = 20, 3


def build(algorithm_class: type, net_arch: list[int], batch_size: int, n_transitions: int) -> DQN:
    # Only the spaces matter here: a finite MDP with OBS_DIM states has a one-hot observation of that size.
    env = FiniteMDPEnv(np.zeros((OBS_DIM, N_ACTIONS, OBS_DIM)), np.zeros((OBS_DIM, N_ACTIONS)))
    model = algorithm_class(
        "MlpPolicy",
        env,
        buffer_size=n_transitions,
        batch_size=batch_size,
        policy_kwargs={"net_arch": net_arch},
        seed=0,
        device="cpu",
    )
    model._setup_learn(total_timesteps=1)
    return model


def fill(adherence: AdherenceDQN, dqn: DQN, rng: np.random.Generator) -> None:
    for _ in range(adherence.buffer_size):
        observation, next_observation = rng.uniform(-1, 1, (2, 1, OBS_DIM)).astype(np.float32)
        recommended, baseline, next_baseline = rng.integers(N_ACTIONS, size=3)
        executed = recommended if rng.random() < 0.5 else baseline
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
    start = time.process_time()
    model.train(gradient_steps=block, batch_size=batch_size)
    return (time.process_time() - start) / block


def fast_env(seed: int) -> HumanComplianceWrapper:
    """A random finite MDP (episodes of ~30 steps) with a human who complies with probability 0.7."""
    rng = np.random.default_rng(seed)
    transitions = rng.dirichlet(np.ones(OBS_DIM), size=(OBS_DIM, N_ACTIONS)) * 0.97
    rewards = rng.normal(size=(OBS_DIM, N_ACTIONS))
    uniform = np.full(N_ACTIONS, 1 / N_ACTIONS)
    return HumanComplianceWrapper(FiniteMDPEnv(transitions, rewards), lambda observation: uniform, theta=0.7)


def time_learn(
    rounds: int, block: int, net_arch: list[int], learning_starts: int, batch_size: int = 32
) -> tuple[dict[str, float], float, np.ndarray]:
    """Median seconds per env step of ``learn()`` for both algorithms, their ratio, the quartiles of round ratios."""
    kwargs = {"learning_starts": learning_starts, "policy_kwargs": {"net_arch": net_arch}, "seed": 0, "device": "cpu",
              "batch_size": batch_size}
    models = {
        "AdherenceDQN": AdherenceDQN("MlpPolicy", fast_env(0), **kwargs),
        "DQN": DQN("MlpPolicy", fast_env(0), **kwargs),
    }
    for model in models.values():  # warm-up, past learning_starts
        model.learn(2 * kwargs["learning_starts"])
    times: dict[str, list[float]] = {name: [] for name in models}
    for round_index in range(rounds):
        names = list(models) if round_index % 2 == 0 else list(models)[::-1]
        for name in names:
            start = time.process_time()
            models[name].learn(block, reset_num_timesteps=False)
            times[name].append((time.process_time() - start) / block)
    medians = {name: float(np.median(values)) for name, values in times.items()}
    round_ratios = np.array(times["AdherenceDQN"]) / np.array(times["DQN"])
    return medians, medians["AdherenceDQN"] / medians["DQN"], np.percentile(round_ratios, [25, 75])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=15)
    parser.add_argument("--block", type=int, default=200, help="gradient steps per timed block")
    parser.add_argument("--batch-size", type=int, default=32)
    parser.add_argument("--net-arch", type=int, nargs="+", default=[128])
    parser.add_argument("--transitions", type=int, default=20_000, help="replay data for the train() timing")
    parser.add_argument("--learn-rounds", type=int, default=9)
    parser.add_argument("--learn-block", type=int, default=2000, help="env steps per timed learn() block")
    parser.add_argument("--learning-starts", type=int, default=1000, help="of learn(); warm-up: twice this")
    parser.add_argument("--output", help="write the report there (e.g. benchmarks/results/train_overhead.md)")
    args = parser.parse_args()
    th.set_num_threads(1)
    load_at_start = os.getloadavg()[0]

    rng = np.random.default_rng(0)
    dqn = build(DQN, args.net_arch, args.batch_size, args.transitions)
    results = {}
    for label, options in (("expected", None), ("sampled", "sampled")):
        adherence = build(AdherenceDQN, args.net_arch, args.batch_size, args.transitions)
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

    learn_medians, learn_ratio, learn_quartiles = time_learn(
        args.learn_rounds, args.learn_block, args.net_arch, args.learning_starts
    )

    lines = [
        "# AdherenceDQN overhead against DQN: train() and learn()",
        "",
        provenance_markdown(),
        # Other processes share the cores: CPU time of this process (one thread) is far less disturbed by them
        # than wall time; still, compare the ratios, not the absolute times.
        f"1-minute load average: {load_at_start:.1f} at the start, {os.getloadavg()[0]:.1f} at the end "
        f"({os.cpu_count()} cores).",
        "",
        f"Batch {args.batch_size}, MLP {args.net_arch}, observation {OBS_DIM}, {N_ACTIONS} actions, one torch "
        f"thread; {args.rounds} alternating rounds of {args.block} gradient steps; medians of CPU time.",
        "",
        "## train(), per gradient step",
        "",
        "| baseline target | AdherenceDQN (ms/step) | DQN (ms/step) | ratio |",
        "|---|---|---|---|",
    ]
    for label, (medians, ratio) in results.items():
        lines.append(f"| {label} | {medians['AdherenceDQN'] * 1e3:.3f} | {medians['DQN'] * 1e3:.3f} | {ratio:.3f} |")
    lines += [
        "",
        "## learn(), per env step",
        "",
        f"A random finite MDP ({OBS_DIM} states, one-hot observation, {N_ACTIONS} actions) behind "
        "HumanComplianceWrapper (uniform baseline, theta 0.7), the same for both; SB3's default DQN settings "
        f"(train_freq 4, batch 32) but learning_starts {args.learning_starts}, MLP {args.net_arch}; "
        f"{args.learn_rounds} alternating rounds of learn({args.learn_block}, reset_num_timesteps=False) after a "
        f"warm-up of {2 * args.learning_starts} steps; medians of CPU time.",
        "",
        "| AdherenceDQN (ms/step) | DQN (ms/step) | ratio | quartiles of the rounds' ratios |",
        "|---|---|---|---|",
        f"| {learn_medians['AdherenceDQN'] * 1e3:.3f} | {learn_medians['DQN'] * 1e3:.3f} | {learn_ratio:.3f} | "
        f"{learn_quartiles[0]:.3f} - {learn_quartiles[1]:.3f} |",
    ]
    report = "\n".join(lines) + "\n"
    write_report(args.output, report)


if __name__ == "__main__":
    main()
