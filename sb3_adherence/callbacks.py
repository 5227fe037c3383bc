"""Callbacks for training with SB3 or rl_zoo3 (``callback: sb3_adherence.callbacks.EpisodeMetricsCallback``)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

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
