"""d3rlpy's offline learners as peers of the offline AdherenceDQN, on the same recorded drives read from Minari.

SB3's maintainers leave offline RL to d3rlpy (SB3 issue #1640), so d3rlpy is what a user would pick instead. Its
``DiscreteCQL``, ``DQN`` and ``DiscreteBC`` learn from the drives as if the driver executed every recommendation
(no compliance in their targets); each is then a recommender (greedy on its Q; BC: its most likely action, the
driver's own mode) followed by the simulated driver with probability theta. :class:`D3rlpyPeerSpec` is their kind of
run in the runner's cache: it records the drives as the offline AdherenceDQN's run does (the same seeds, so the same
drives), writes them as a Minari dataset, reads that back into d3rlpy, trains, and evaluates the one model at each
theta. Needs the ``offline`` extra and d3rlpy (see the Makefile).
"""

from __future__ import annotations

import os
import tempfile
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from benchmarks.runner.envs import make_env
from benchmarks.runner.models import algorithm_kwargs, curve_point, spec_record
from benchmarks.runner.specs import RunSpec
from benchmarks.structural_edge.stages import DRIVE_SEED_START, driver_value, evaluate

#: The d3rlpy learners by method name: their config class in ``d3rlpy.algos``.
D3RLPY_CONFIGS = {
    "d3rlpy_discrete_cql": "DiscreteCQLConfig",
    "d3rlpy_dqn": "DQNConfig",
    "d3rlpy_discrete_bc": "DiscreteBCConfig",
}
#: Learners with a Q function (their recommendation is greedy on it, and their values are reported).
Q_LEARNERS = ("d3rlpy_discrete_cql", "d3rlpy_dqn")
#: The Minari dataset id the drives of a run are written under (in a folder of the run's own).
MINARI_ID = "lane-change/driver-alone-v0"


def mdp_dataset(minari_dataset: Any) -> Any:
    """A Minari dataset of drives as d3rlpy's ``MDPDataset``, every transition with its own next observation.

    d3rlpy stores one observation per step and takes the next step's as the next observation; an episode's last
    step has none unless it is terminal (then none is needed). So an episode that did not end in a terminal state
    gets its final observation as an extra row (action 0, reward 0, marked as a timeout), which d3rlpy never
    samples as a transition but reads as the last step's next observation: its target bootstraps from the right
    state. (``d3rlpy.datasets.get_minari`` stacks Minari's n + 1 observations against n actions instead.)
    """
    from d3rlpy.constants import ActionSpace
    from d3rlpy.dataset import MDPDataset

    columns: dict[str, list[np.ndarray]] = {name: [] for name in ("observations", "actions", "rewards", "terminals",
                                                                   "timeouts")}  # fmt: skip
    for episode in minari_dataset.iterate_episodes():
        observations, n_steps = np.asarray(episode.observations), len(episode)
        terminated = bool(episode.terminations[-1])
        extra = 0 if terminated else 1
        columns["observations"].append(observations[: n_steps + extra])
        columns["actions"].append(np.concatenate([episode.actions, np.zeros(extra, dtype=episode.actions.dtype)]))
        columns["rewards"].append(np.concatenate([episode.rewards, np.zeros(extra, dtype=episode.rewards.dtype)]))
        ends = np.zeros(n_steps + extra, dtype=np.float32)
        ends[-1] = 1.0
        columns["terminals"].append(ends if terminated else np.zeros_like(ends))
        columns["timeouts"].append(np.zeros_like(ends) if terminated else ends)
    arrays = {name: np.concatenate(values) for name, values in columns.items()}
    arrays["rewards"] = arrays["rewards"].reshape(-1, 1)
    return MDPDataset(**arrays, action_space=ActionSpace.DISCRETE, action_size=int(minari_dataset.action_space.n))


def build_learner(method: str, hyperparameters: dict[str, Any], conservative_weight: float) -> Any:
    """The d3rlpy learner of ``method`` with the AdherenceDQN zoo file's network, learning rate, batch, gamma.

    :param hyperparameters: the zoo file's algorithm kwargs (``policy_kwargs``' ``net_arch``, ``learning_rate``,
        ``batch_size``, ``gamma``, ``target_update_interval``)
    :param conservative_weight: DiscreteCQL's alpha (the weight of the same penalty as ``learn_offline``'s)
    """
    import d3rlpy
    from d3rlpy.models.encoders import VectorEncoderFactory

    encoder = VectorEncoderFactory(hidden_units=list(hyperparameters["policy_kwargs"]["net_arch"]), activation="relu")
    common = {"encoder_factory": encoder, "learning_rate": hyperparameters["learning_rate"],
              "batch_size": hyperparameters["batch_size"]}  # fmt: skip
    if method in Q_LEARNERS:
        common.update(gamma=hyperparameters["gamma"], target_update_interval=hyperparameters["target_update_interval"])
    if method == "d3rlpy_discrete_cql":
        common["alpha"] = conservative_weight
    config = getattr(d3rlpy.algos, D3RLPY_CONFIGS[method])(**common)
    return config.create(device="cpu:0")


class GreedyRecommender:
    """A trained d3rlpy learner with SB3's ``predict``: its greedy action (BC: the most likely one)."""

    def __init__(self, learner: Any) -> None:
        self.learner = learner

    def predict(self, observation: np.ndarray, deterministic: bool = True) -> tuple[np.ndarray, None]:
        """The learner's greedy action at one observation."""
        return self.learner.predict(np.asarray(observation, dtype=np.float32)[None])[0], None


def value_estimates(learner: Any, method: str, dataset: Any) -> dict[str, float]:
    """Mean ``max_u Q(x, u)`` and ``Q(x, executed action)`` over the recorded states (NaN for BC, which has no Q)."""
    if method not in Q_LEARNERS:
        return {"q_max": float("nan"), "q_executed": float("nan")}
    observations = dataset.observations.astype(np.float32)
    q_values = np.stack([
        learner.predict_value(observations, np.full(len(observations), action))
        for action in range(dataset.n_actions)
    ], axis=1)  # fmt: skip
    executed = q_values[np.arange(len(q_values)), dataset.executed_actions]
    return {"q_max": float(q_values.max(axis=1).mean()), "q_executed": float(executed.mean())}


@dataclass(frozen=True)
class D3rlpyPeerSpec(RunSpec):
    """Record the drives (as the offline AdherenceDQN's run), learn from them with d3rlpy, evaluate at each theta.

    ``theta`` is the recorded drives' (0: the driver alone); the stages are the one model at each of ``thetas``.

    :param n_drives: recorded drives, at seeds ``DRIVE_SEED_START + seed * n_drives + i``
    :param gradient_steps: d3rlpy's gradient steps
    :param conservative_weight: DiscreteCQL's alpha (0 for the other learners)
    :param thetas: the drivers the recommender meets
    """

    n_drives: int = 1
    gradient_steps: int = 1
    conservative_weight: float = 0.0
    thetas: tuple[float, ...] = ()

    @property
    def name(self) -> str:
        """File name of the cached result."""
        return f"{super().name}_alpha{self.conservative_weight:g}"

    def stage_inputs(self) -> tuple[Any, ...]:
        """The recorded data, the training and the drivers met (in the cache key)."""
        return ("d3rlpy", self.n_drives, self.gradient_steps, self.conservative_weight, self.thetas)

    def execute(self) -> dict[str, Any]:
        """Do the run: record, write and read the Minari dataset, train, evaluate at each theta."""
        import logging

        import d3rlpy
        import minari
        import structlog
        import torch as th
        from d3rlpy.logging import NoopAdapterFactory

        from sb3_adherence import OfflineDataset, record_driver_drives

        started, cpu_started = time.perf_counter(), time.process_time()
        th.set_num_threads(1)
        # d3rlpy logs every epoch and its parameters through structlog: warnings only.
        structlog.configure(wrapper_class=structlog.make_filtering_bound_logger(logging.WARNING))
        budget, env_id = self.budget, self.budget.env_id
        hyperparameters, env_kwargs, _ = algorithm_kwargs(self)
        recording_env = make_env(0.0, env_kwargs, env_id)
        dataset = record_driver_drives(recording_env, self.n_drives, seed=DRIVE_SEED_START + self.seed * self.n_drives)
        previous = os.environ.get("MINARI_DATASETS_PATH")
        with tempfile.TemporaryDirectory() as directory:
            os.environ["MINARI_DATASETS_PATH"] = directory
            try:
                dataset.to_minari(MINARI_ID, recording_env, author="sb3-adherence benchmarks",
                                  author_email="none", code_permalink="benchmarks/offline_peers.py")  # fmt: skip
                drives = minari.load_dataset(MINARI_ID)
                if OfflineDataset.from_minari(drives).n_episodes != dataset.n_episodes:
                    raise RuntimeError("The Minari dataset does not hold the recorded drives.")
                replay = mdp_dataset(drives)
            finally:
                if previous is None:
                    os.environ.pop("MINARI_DATASETS_PATH", None)
                else:
                    os.environ["MINARI_DATASETS_PATH"] = previous
        d3rlpy.seed(self.seed)
        learner = build_learner(self.method, hyperparameters, self.conservative_weight)
        learner.fit(replay, n_steps=self.gradient_steps, n_steps_per_epoch=self.gradient_steps, show_progress=False,
                    logger_adapter=NoopAdapterFactory(), save_interval=self.gradient_steps + 1)  # fmt: skip
        recommender, values = GreedyRecommender(learner), value_estimates(learner, self.method, dataset)
        stages = []
        for theta in self.thetas:
            record = spec_record(self)
            record["spec"]["theta"] = theta
            validation = curve_point(recommender, make_env(theta, env_kwargs, env_id), budget.validation_seeds, 0,
                                     evaluate)  # fmt: skip
            test = evaluate(recommender, make_env(theta, env_kwargs, env_id), budget.test_seeds)
            record.update(curve=[{**validation, "gradient_steps": self.gradient_steps, **values}], test=test,
                          n_timesteps=0, n_updates=self.gradient_steps, **values)  # fmt: skip
            stages.append(record)
        record = spec_record(self)
        record["spec"].update(conservative_weight=self.conservative_weight, gradient_steps=[self.gradient_steps],
                              n_drives=self.n_drives)  # fmt: skip
        record.update(stages=stages, n_transitions=len(dataset), n_timesteps=0,
                      driver_value=driver_value(dataset, hyperparameters["gamma"]),
                      max_reward=float(dataset.rewards.max()))  # fmt: skip
        return {**record, "seconds": time.perf_counter() - started, "cpu_seconds": time.process_time() - cpu_started}
