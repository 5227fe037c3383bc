"""The study's logs as an :class:`~sb3_adherence.OfflineDataset`: the person's drives without advice.

Every action in a block without advice is the person's own choice, which is what
:func:`~sb3_adherence.learn_offline` learns from. Only complete episodes are exported. The probability fields
are the fitted own policy's p(b | x) at each situation (:class:`~.fit.OwnPolicy`); the own choice at the next
state is the next decision's action, and at an episode's end the fitted policy's most likely action there (the
target of a terminated step does not read it; a truncated step's bootstrap reads its probabilities).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from sb3_adherence.adherence_dqn.dataset import OfflineDataset
from sb3_adherence.study.driving import SITUATION_FIELDS
from sb3_adherence.study.fit import OwnPolicy, situation_cells


def to_offline_dataset(decisions: Any, episodes: Any, own_policy: OwnPolicy) -> OfflineDataset:
    """The complete episodes without advice of :func:`~.logs.read_logs`'s tables as an OfflineDataset.

    :param decisions: the decisions table
    :param episodes: the episodes table (for the outcomes and final observations)
    :param own_policy: the person's fitted own policy (``fit_compliance(...).own_policy``)
    :return: the dataset, episodes in log order
    """
    alone = decisions[decisions["recommendation"].isna()]
    ends = episodes[episodes["status"] == "complete"].set_index(["session", "episode"])
    columns: dict[str, list[Any]] = {name: [] for name in OfflineDataset.field_names()}
    for index, ((session, episode), rows) in enumerate(alone.groupby(["session", "episode"], sort=False)):
        rows = rows.sort_values("step")
        end = ends.loc[(session, episode)]
        final = pd.DataFrame([{field: end[f"final_{field}"] for field in SITUATION_FIELDS}])
        probs = own_policy.probs(situation_cells(rows))
        final_probs = own_policy.probs(situation_cells(final))
        actions = rows["action"].to_numpy(np.int64)
        observations = np.array(rows["observation"].tolist(), dtype=np.float32)
        n = len(rows)
        terminated = np.zeros(n, dtype=bool)
        truncated = np.zeros(n, dtype=bool)
        (terminated if end["outcome"] == "terminated" else truncated)[-1] = True
        episode_columns = {
            "observations": observations,
            "executed_actions": actions,
            "rewards": rows["reward"].to_numpy(np.float32),
            "next_observations": np.vstack([observations[1:], np.array([end["final_observation"]], np.float32)]),
            "terminated": terminated,
            "truncated": truncated,
            "baseline_actions": actions,
            "baseline_probs": probs,
            "next_baseline_actions": np.append(actions[1:], final_probs[0].argmax()),
            "next_baseline_probs": np.vstack([probs[1:], final_probs]),
            "episode_ids": np.full(n, index),
        }
        for name, value in episode_columns.items():
            columns[name].append(value)
    if not columns["rewards"]:
        raise ValueError("No complete episode without advice in the logs: nothing to export.")
    return OfflineDataset(**{name: np.concatenate(parts) for name, parts in columns.items()})
