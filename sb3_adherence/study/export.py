"""The study's logs as an :class:`~sb3_adherence.OfflineDataset` (the drives without advice) and as Minari (all).

**OfflineDataset** (:func:`to_offline_dataset`). Every action in a block without advice is the person's own
choice, which is what :func:`~sb3_adherence.learn_offline` learns from. Only complete episodes are exported. The
probability fields are the fitted own policy's p(b | x) at each situation (:class:`~.fit.OwnPolicy`); the own
choice at the next state is the next decision's action, and at an episode's end the fitted policy's most likely
action there (the target of a terminated step does not read it; a truncated step's bootstrap reads its
probabilities).

**Minari** (:func:`to_minari`): every complete episode of every block, written by the project's one Minari writer
(:func:`~sb3_adherence.adherence_dqn.minari_io.write_episodes`), so d3rlpy and other offline-RL libraries read
them. ``actions`` are the person's actions; the infos (entry ``k`` with observation ``k``, the last at the final
observation, where no decision was taken) hold ``recommendation`` (-1: none), ``block``, ``condition`` and
``participant``; each episode's metadata its session, episode number, seed, block, condition, participant and
outcome. It stores what was logged, nothing fitted. An episode cut by a crash or a closed tab has no decisions in
the logs (they are written at its end): it cannot be exported, and the dataset's description and
:attr:`StudyExport.incomplete` say which were cut.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
import pandas as pd

from sb3_adherence.adherence_dqn.dataset import OfflineDataset
from sb3_adherence.envs.lane_change.config import LaneChangeConfig
from sb3_adherence.envs.lane_change.logic import N_ACTIONS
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


#: The Minari infos' value of ``recommendation`` where there was none (a block without advice, the final observation).
NO_RECOMMENDATION = -1
#: The per-step fields of the study's Minari infos taken from the decision rows (besides ``recommendation``).
STEP_FIELDS = ("block", "condition", "participant")
#: Each Minari episode's metadata, from the episodes table.
EPISODE_FIELDS = ("session", "episode", "episode_seed", "block", "condition", "participant", "outcome")
MINARI_DESCRIPTION = (
    "Decisions of a person in an sb3-adherence study (python -m sb3_adherence.study), every complete episode of every "
    "block. actions: the person's actions (0 left, 1 keep, 2 right); infos['recommendation'][k]: the advice shown at "
    "observation k (-1: none); infos['block'], infos['condition'] (none, rule:<name>, model:<file>), "
    "infos['participant']: per step; episode metadata: session, episode, episode_seed, block, condition, "
    "participant, outcome."
)


@dataclass(frozen=True)
class StudyExport:
    """What :func:`to_minari` wrote.

    :param dataset: the Minari dataset
    :param n_episodes: complete episodes written
    :param incomplete: (session, episode) of the episodes cut before their end: not written (no decisions logged)
    """

    dataset: Any
    n_episodes: int
    incomplete: tuple[tuple[str, int], ...]


def incomplete_episodes(episodes: Any) -> tuple[tuple[str, int], ...]:
    """(session, episode) of each episode of :func:`~.logs.read_logs`'s table cut before its end."""
    cut = episodes[episodes["status"] != "complete"]
    return tuple(zip(cut["session"].astype(str), cut["episode"].astype(int).tolist(), strict=True))


def to_minari(decisions: Any, episodes: Any, dataset_id: str, config: LaneChangeConfig, **metadata: Any) -> StudyExport:
    """Write every complete episode of :func:`~.logs.read_logs`'s tables as a new Minari dataset.

    :param decisions: the decisions table
    :param episodes: the episodes table
    :param dataset_id: the new dataset's id, e.g. ``"study/pilot-1-v0"`` (Minari refuses an id that exists)
    :param config: the study's env config (``StudySpec.env``): the dataset's env is LaneChange-v0 made with it
    :param metadata: further keyword arguments of ``minari.create_dataset_from_buffers`` (``author``, ...)
    :return: the dataset, the number of episodes written, the incomplete episodes left out
    :raises ValueError: if the logs hold no complete episode, or a complete episode has no decisions
    """
    from sb3_adherence.adherence_dqn.minari_io import MinariEpisode, write_episodes

    if episodes.empty or not (episodes["status"] == "complete").any():
        raise ValueError("No complete episode in the logs: nothing to export (is --log-dir the study's log folder?).")
    incomplete = incomplete_episodes(episodes)
    steps = dict(iter(decisions.groupby(["session", "episode"], sort=False))) if not decisions.empty else {}
    written = []
    for _, end in episodes[episodes["status"] == "complete"].iterrows():
        rows = steps.get((end["session"], end["episode"]))
        if rows is None:
            raise ValueError(
                f"Episode {end['episode']} of session {end['session']} is complete but has no decisions in the logs: "
                "the session file was edited or cut; remove that session's file or restore it."
            )
        rows = rows.sort_values("step")
        last = np.arange(len(rows)) == len(rows) - 1
        recommendation = rows["recommendation"].fillna(NO_RECOMMENDATION).to_numpy(np.int64)
        infos: dict[str, Any] = {"recommendation": np.append(recommendation, NO_RECOMMENDATION)}
        # Lists of str: Minari writes them as HDF5 strings (a numpy unicode array it cannot write).
        infos.update({name: [*map(str, rows[name]), str(end[name])] for name in STEP_FIELDS})
        written.append(MinariEpisode(
            observations=np.array([*rows["observation"], end["final_observation"]], dtype=np.float32),
            actions=rows["action"].to_numpy(np.int64),
            rewards=rows["reward"].to_numpy(np.float64),
            terminations=last & (end["outcome"] == "terminated"),
            truncations=last & (end["outcome"] == "truncated"),
            infos=infos,
            metadata={name: _plain(end[name]) for name in EPISODE_FIELDS},
        ))  # fmt: skip
    description = MINARI_DESCRIPTION + (
        f" Not in it: {len(incomplete)} episode(s) cut before their end (a crash or a closed tab; their decisions "
        f"were never written), (session, episode) {list(incomplete)}." if incomplete else ""
    )
    metadata = {"author": "sb3-adherence study", "author_email": "none", "code_permalink": "sb3_adherence.study",
                **metadata}  # fmt: skip
    env = gym.make("LaneChange-v0", config=config.as_dict())
    dataset = write_episodes(written, dataset_id, env, N_ACTIONS, description, "a person in a study", **metadata)
    return StudyExport(dataset, len(written), incomplete)


def _plain(value: Any) -> Any:
    """A table's value as plain JSON (numpy scalars to Python's)."""
    return value.item() if isinstance(value, np.generic) else value
