"""How well AdherenceDQN's compliance estimate tracks a driver whose compliance drifts from 0.8 to 0.3.

The lane MDP of tests/mdps.py (3 states, 3 actions, fast) with a driver whose compliance is the same for every
state and recommendation but drifts over training steps: 0.8 until ``--drift-begin``, then linearly to 0.3 over
``--drift-duration`` steps, then 0.3. Compared: the constant model's estimator with forgetting factors 1 (running
mean), 0.999 and 0.99, and the contextual model (a ComplianceNet trained from the replay buffer) with a large
and a small buffer. Tracking error at a time = |theta_hat - theta| (the contextual model: the mean over the nine
(state, recommendation) pairs). Phase means per run, then mean and 95% t-interval across training seeds.

    python -m benchmarks.compliance_drift [--seeds 5] [--steps 8000] [--workers 2] [--output]
"""

from __future__ import annotations

import argparse
import os

import numpy as np
import pandas as pd
import torch as th
from stable_baselines3.common.callbacks import BaseCallback

from benchmarks.runner import stats
from benchmarks.runner.cli import count
from benchmarks.runner.paths import RESULTS
from benchmarks.runner.provenance import provenance, provenance_markdown, write_report
from benchmarks.variants import algorithm_class
from sb3_adherence import DriftingCompliance, linear_drift
from tests.mdps import LANE_GAMMA, lane_env  # the test suite's lane MDP, imported from the repository root

THETA_BEFORE, THETA_AFTER = 0.8, 0.3
#: Error within which an estimate counts as having caught up with the new compliance level.
SETTLED_ERROR = 0.05
METHODS = {
    "constant, forgetting 1": {"theta_forgetting": 1.0},
    "constant, forgetting 0.999": {"theta_forgetting": 0.999},
    "constant, forgetting 0.99": {"theta_forgetting": 0.99},
    "contextual, buffer 20000": {"compliance_model": "contextual", "buffer_size": 20_000},
    "contextual, buffer 2000": {"compliance_model": "contextual", "buffer_size": 2_000},
}
TRAINING = {
    "gamma": LANE_GAMMA,
    "learning_rate": 2e-3,
    "learning_starts": 200,
    "train_freq": 4,
    "target_update_interval": 200,
    "exploration_fraction": 0.2,
    "exploration_final_eps": 0.1,
    "buffer_size": 20_000,
    "policy_kwargs": {"net_arch": [32]},
}


class TrackingCallback(BaseCallback):
    """Every ``every`` steps: the true compliance level and the model's estimate of it."""

    def __init__(self, schedule, every: int) -> None:
        super().__init__()
        self.schedule, self.every = schedule, every
        self.rows: list[dict[str, float]] = []

    def _on_step(self) -> bool:
        if self.num_timesteps % self.every == 0:
            theta = self.schedule(self.num_timesteps)
            estimates = self.model.predict_compliance(np.eye(3, dtype=np.float32))
            self.rows.append(
                {
                    "step": self.num_timesteps,
                    "theta": theta,
                    "estimate": float(estimates.mean()),
                    "error": float(np.abs(estimates - theta).mean()),
                }
            )
        return True


def run(job: tuple[str, int, argparse.Namespace]) -> pd.DataFrame:
    method, seed, args = job
    th.set_num_threads(1)
    schedule = linear_drift(THETA_BEFORE, THETA_AFTER, args.drift_begin, args.drift_duration)
    kwargs = {**TRAINING, **METHODS[method]}
    if kwargs.get("compliance_model") == "contextual":
        kwargs["compliance_model_kwargs"] = {"net_arch": [32]}
    algorithm = algorithm_class("adherence_dqn", kwargs)
    model = algorithm("MlpPolicy", lane_env(DriftingCompliance(schedule)), seed=seed, device="cpu", **kwargs)
    callback = TrackingCallback(schedule, args.every)
    model.learn(args.steps, callback=callback)
    return pd.DataFrame(callback.rows).assign(method=method, seed=seed)


def phases(args: argparse.Namespace) -> dict[str, tuple[int, int]]:
    ramp_end = args.drift_begin + args.drift_duration
    return {
        f"before ({args.drift_begin // 2}-{args.drift_begin})": (args.drift_begin // 2, args.drift_begin),
        f"drift ({args.drift_begin}-{ramp_end})": (args.drift_begin, ramp_end),
        f"after ({ramp_end}-{args.steps})": (ramp_end, args.steps + 1),
        f"last {args.steps // 6}": (args.steps - args.steps // 6, args.steps + 1),
    }


def catch_up_step(curve: pd.DataFrame, ramp_end: int) -> float:
    """The first step, from the end of the drift on, where the error is below SETTLED_ERROR (NaN: never)."""
    after = curve[(curve.step >= ramp_end) & (curve.error < SETTLED_ERROR)]
    return float(after.step.iloc[0]) if len(after) else float("nan")


def interval(values: np.ndarray, digits: int = 3) -> str:
    """Mean [95% CI] across seeds (the project's statistics, rliable), ``n`` given."""
    estimate = stats.aggregate(values, "mean")
    return f"{estimate.format(digits)} (n={estimate.n})"


def report(curves: pd.DataFrame, args: argparse.Namespace, recorded: dict[str, str]) -> str:
    ramp_end = args.drift_begin + args.drift_duration
    rows = []
    for method in METHODS:
        runs = [curve for _, curve in curves[curves.method == method].groupby("seed")]
        row = {"method": method}
        for name, (low, high) in phases(args).items():
            row[f"error {name}"] = interval(
                np.array([curve[(curve.step >= low) & (curve.step < high)].error.mean() for curve in runs])
            )
        caught_up = np.array([catch_up_step(curve, ramp_end) for curve in runs]) - ramp_end
        never = int(np.isnan(caught_up).sum())
        row[f"steps after the drift to come within {SETTLED_ERROR}"] = (
            f"not within the run ({never} of {len(runs)})"
            if never == len(runs)
            else interval(caught_up, digits=0) + (f" ({never} of {len(runs)} runs never)" if never else "")
        )
        rows.append(row)
    header = list(rows[0])
    table = "\n".join(
        ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
        + ["| " + " | ".join(row.values()) + " |" for row in rows]
    )
    return (
        "# Tracking a drifting compliance level\n\n"
        + provenance_markdown(recorded)
        + f"\nLane MDP (tests/mdps.py), compliance {THETA_BEFORE} until step {args.drift_begin}, linearly to "
        f"{THETA_AFTER} by step {ramp_end}, then {THETA_AFTER}; same for every state and recommendation. "
        f"{args.steps} training steps, {args.seeds} training seeds per method; estimate read every {args.every} "
        "steps. Error = |theta_hat - theta| (contextual: mean over the nine (state, recommendation) pairs); "
        "phase means per run, mean [95% stratified-bootstrap CI] across seeds (rliable).\n\n"
        + table
        + "\n\n![tracking](compliance_drift.png)\n"
    )


def plot(curves: pd.DataFrame, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, (top, bottom) = plt.subplots(2, 1, figsize=(9, 7), sharex=True)
    truth = curves.groupby("step").theta.first()
    top.plot(truth.index, truth.to_numpy(), color="black", linewidth=2, label="true theta")
    for method in METHODS:
        by_step = curves[curves.method == method].groupby("step")
        for axis, column in ((top, "estimate"), (bottom, "error")):
            mean, low, high = by_step[column].mean(), by_step[column].min(), by_step[column].max()
            (line,) = axis.plot(mean.index, mean.to_numpy(), label=method)
            axis.fill_between(mean.index, low.to_numpy(), high.to_numpy(), color=line.get_color(), alpha=0.15)
    top.set_ylabel("theta_hat (mean over seeds; band: min-max)")
    bottom.set_ylabel("|theta_hat - theta|")
    bottom.axhline(SETTLED_ERROR, color="gray", linestyle=":", linewidth=1)
    bottom.set_xlabel("training step")
    top.legend(fontsize=8)
    figure.tight_layout()
    figure.savefig(path, dpi=120)


def main(argv: list[str] | None = None) -> None:
    """Run every method on every seed, print the report, and with --output write it and the figure."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=count, default=5)
    parser.add_argument("--steps", type=int, default=8_000)
    parser.add_argument("--drift-begin", type=int, default=2_500)
    parser.add_argument("--drift-duration", type=int, default=1_500)
    parser.add_argument("--every", type=int, default=100)
    parser.add_argument("--workers", type=count, default=2)
    parser.add_argument("--output", action="store_true", help="write benchmarks/results/compliance_drift.md/.png")
    args = parser.parse_args(argv)
    from tqdm.contrib.concurrent import process_map

    recorded = provenance()
    jobs = [(method, seed, args) for seed in range(args.seeds) for method in METHODS]
    curves = pd.concat(process_map(run, jobs, max_workers=args.workers, chunksize=1))
    text = report(curves, args, recorded)
    if args.output:
        write_report(os.path.join(RESULTS, "compliance_drift.md"), text)
        plot(curves, os.path.join(RESULTS, "compliance_drift.png"))
    else:
        print(text)


if __name__ == "__main__":
    main()
