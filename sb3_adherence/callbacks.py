"""Callbacks for training with SB3 or rl_zoo3 (``callback: sb3_adherence.callbacks.EpisodeMetricsCallback``)."""

from __future__ import annotations

import sys
import time
from collections.abc import Mapping
from typing import Any, TextIO

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from sb3_adherence.evaluation import EPISODE_METRICS, REWARD_COMPONENTS_KEY


class EpisodeMetricsCallback(BaseCallback):
    """Log per-episode metrics from the final step's info, averaged over each logging interval.

    At every episode end, each of :data:`EPISODE_METRICS` present in the info is recorded as
    ``<prefix>/<key>``, and each entry of the info's ``episode_reward_components`` dict as
    ``<prefix>/reward_<name>``. Keys that are absent are skipped, so the callback works with any env.
    Values are recorded with ``logger.record_mean`` and reach tensorboard when the algorithm dumps its logs.

    :param prefix: the logger namespace of the metrics
    :param verbose: verbosity level
    """

    def __init__(self, prefix: str = "episode", verbose: int = 0) -> None:
        super().__init__(verbose)
        self.prefix = prefix

    def _on_step(self) -> bool:
        for done, info in zip(self.locals["dones"], self.locals["infos"], strict=True):
            if done:
                self.record_episode(info)
        return True

    def record_episode(self, info: Mapping[str, Any]) -> None:
        """Record the metrics of one finished episode.

        :param info: the info dict of the episode's final step
        """
        for key in EPISODE_METRICS:
            # A NaN (no travel time for a crashed drive) would turn the interval's mean into NaN.
            if key in info and np.isfinite(float(info[key])):
                self.logger.record_mean(f"{self.prefix}/{key}", float(info[key]))
        for name, value in info.get(REWARD_COMPONENTS_KEY, {}).items():
            self.logger.record_mean(f"{self.prefix}/reward_{name}", float(value))


class ProgressLineCallback(BaseCallback):
    """Print a progress line ``n_lines`` times during training: steps, elapsed and remaining time, recent return.

    A plain line, unlike SB3's ``progress_bar=True`` (which needs ``tqdm`` and ``rich``), also reads well in a log
    file or CI output. The line adds ``theta_hat`` for a model that has one.

    :param n_lines: how many lines over the run (one every ``1 / n_lines`` of the total steps)
    :param file: where to print (default: standard output)
    :param verbose: verbosity level
    """

    def __init__(self, n_lines: int = 10, file: TextIO | None = None, verbose: int = 0) -> None:
        super().__init__(verbose)
        if n_lines < 1:
            raise ValueError(f"n_lines must be at least 1, got {n_lines}.")
        self.n_lines = n_lines
        self.file = file
        self.start_time = 0.0
        self.start_timesteps = 0
        self.lines_printed = 0

    def _on_training_start(self) -> None:
        self.start_time = time.perf_counter()
        self.start_timesteps = self.num_timesteps
        self.lines_printed = 0

    def _on_step(self) -> bool:
        total = self.model._total_timesteps
        run_steps, done_steps = total - self.start_timesteps, self.num_timesteps - self.start_timesteps
        # A line is due at every 1 / n_lines of the run (integers: exact); a step of several envs may pass two.
        if done_steps * self.n_lines >= (self.lines_printed + 1) * run_steps:
            self.lines_printed = done_steps * self.n_lines // max(run_steps, 1)
            print(self.progress_line(total), file=self.file or sys.stdout, flush=True)
        return True

    def progress_line(self, total: int) -> str:
        """The line for the current step.

        :param total: the step count at which training ends
        :return: e.g. ``"  4000/20000 steps (20%) | 18 s, ~72 s left | episode return -41.3 | theta_hat 0.507"``
        """
        elapsed = time.perf_counter() - self.start_time
        done_steps = self.num_timesteps - self.start_timesteps
        remaining = elapsed / done_steps * (total - self.num_timesteps) if done_steps else float("nan")
        width = len(str(total))
        parts = [
            f"{self.num_timesteps:>{width}}/{total} steps ({self.num_timesteps / total:.0%})",
            f"{elapsed:.0f} s, ~{remaining:.0f} s left",
        ]
        if self.model.ep_info_buffer:  # filled by the Monitor wrapper that SB3 adds
            parts.append(f"episode return {np.mean([info['r'] for info in self.model.ep_info_buffer]):.1f}")
        if hasattr(self.model, "theta_hat"):
            parts.append(f"theta_hat {self.model.theta_hat:.3f}")
        return " | ".join(parts)
