"""The envs of a run: the benchmark's env (evaluation) and the env it trains on (vector env, shaping, normalization)."""

from __future__ import annotations

from typing import Any

import gymnasium as gym

from benchmarks.runner.specs import ENV_ID, RunSpec
from sb3_adherence.zoo_config import read_zoo_n_envs, read_zoo_normalize

#: The vector entry point of the envs that have a native vector env (LaneChange-v0, LaneChangeSituations-v0).
NATIVE_VECTOR_ENTRY_POINT = "sb3_adherence.envs.lane_change.vector:LaneChangeVectorEnv"
#: Compliance models whose human changes during training (``config["compliance"]``): one env only, so that the test
#: episodes meet the human where training left it.
CHANGING_HUMANS = ("drift", "trust")


def make_env(theta: float, env_kwargs: dict[str, Any], env_id: str = ENV_ID) -> gym.Env:
    """The benchmark's env (``env_id``) at true compliance ``theta``."""
    import sb3_adherence  # noqa: F401  (registers the project's envs)

    return gym.make(env_id, **{**env_kwargs, "theta": theta})


def make_training_env(theta: float, env_kwargs: dict[str, Any], env_id: str, n_envs: int, seed: int) -> Any:
    """The env a run trains on: ``n_envs`` 1: :func:`make_env`; more: the env's native vector env.

    The native vector env (:func:`~sb3_adherence.envs.lane_change.vector.make_sb3_vec_env`) steps its ``n_envs``
    scenes in one call; sub-env ``i`` is reset with ``seed + i``, as SB3 seeds the envs of a ``DummyVecEnv``. The zoo
    file's hyperparameters are used as written; on N envs SB3 reads them so: ``train_freq`` counts vector steps (N
    transitions each), ``gradient_steps: -1`` is as many gradient steps as transitions collected (one per
    transition, as with one env); ``n_timesteps``, ``learning_starts``, ``buffer_size`` and the exploration schedule
    count transitions, and ``target_update_interval`` transitions rounded down to a multiple of N (the target
    network is updated every ``target_update_interval // N`` vector steps). Evaluation stays on single envs.

    :param theta: the true compliance
    :param env_kwargs: the zoo file's env kwargs (with the spec's env config)
    :param env_id: the registered env
    :param n_envs: the zoo file's ``n_envs``
    :param seed: the run's seed
    :return: a gymnasium env (one env) or an SB3 ``VecEnv``
    :raises ValueError: ``n_envs > 1`` where ``env_id`` has no native vector env, or with a human that changes
        during training (``compliance`` drift or trust)
    """
    if n_envs == 1:
        return make_env(theta, env_kwargs, env_id)
    import sb3_adherence  # noqa: F401  (registers the project's envs)
    from sb3_adherence.envs.lane_change.vector import make_sb3_vec_env

    registration = gym.spec(env_id)
    if registration.vector_entry_point != NATIVE_VECTOR_ENTRY_POINT:
        raise ValueError(
            f"n_envs is {n_envs}, but {env_id} has no native vector env (only the envs registered with "
            f"vector_entry_point={NATIVE_VECTOR_ENTRY_POINT!r} have): write n_envs: 1 (or leave it out) in the "
            "zoo file of this env's runs."
        )
    venv = make_sb3_vec_env(n_envs, seed=seed, **{**registration.kwargs, **env_kwargs, "theta": theta})
    compliance = venv.get_attr("config", [0])[0].compliance
    if compliance in CHANGING_HUMANS:
        venv.close()
        raise ValueError(
            f"n_envs is {n_envs} with compliance {compliance!r}: the test episodes meet that human where training "
            "left it, and N envs train N humans; use a zoo file without n_envs for this env config."
        )
    return venv


def normalized_training_env(env: Any, normalize: dict[str, Any]) -> Any:
    """The training env in ``VecNormalize``, as rl-zoo wraps it for a zoo file's ``normalize`` (rewards only).

    The learner then trains on rewards divided by the running scale of its discounted return (clipped), which
    SB3's off-policy algorithms apply when they sample the replay buffer; the evaluations (learning curves, test
    episodes) score raw returns on their own envs. A single env gets SB3's own wrapping first (``Monitor``,
    ``DummyVecEnv``).

    :param env: the env of :func:`make_training_env`
    :param normalize: VecNormalize's kwargs (:func:`~sb3_adherence.zoo_config.read_zoo_normalize`)
    :raises ValueError: the observations would be normalized (``norm_obs`` is not False): the runner evaluates the
        model on raw observations
    """
    from stable_baselines3.common.vec_env import VecNormalize

    if normalize.get("norm_obs", True):
        raise ValueError(
            f"normalize is {normalize}: the benchmarks evaluate a model on raw observations, so only rewards can be "
            'normalized: write normalize: "dict(norm_obs=False, norm_reward=True)" in the zoo file.'
        )
    return VecNormalize(as_vec_env(env), **normalize)


def as_vec_env(env: Any) -> Any:
    """``env`` as SB3 would wrap a single env (``Monitor`` in a ``DummyVecEnv``); a VecEnv as it is."""
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv

    if isinstance(env, VecEnv):
        return env
    return DummyVecEnv([lambda: Monitor(env)])


def training_env(spec: RunSpec, zoo_path: str, env_kwargs: dict[str, Any], gamma: float) -> Any:
    """The env ``spec``'s learner trains on: its zoo file's envs, shaped where asked, normalized as the file says.

    The zoo file's ``n_envs`` envs (:func:`make_training_env`), the route potential's shaping where the method asks
    for it (``Method.route_potential``), and the zoo file's reward normalization outside both.

    :param spec: the run
    :param zoo_path: its zoo file
    :param env_kwargs: the zoo file's env kwargs with the run's env config
    :param gamma: the learner's discount factor (of the shaping and of the normalized return; SB3's 0.99 where the
        zoo file sets none, as VecNormalize's own gamma no longer stands in for it)
    """
    env_id = spec.budget.env_id
    env = make_training_env(spec.theta, env_kwargs, env_id, read_zoo_n_envs(zoo_path, env_id), spec.seed)
    if spec.definition.route_potential:  # inside the normalization: it scales the rewards the learner trains on
        from sb3_adherence.envs.lane_change.shaping import RoutePotentialShaping

        env = RoutePotentialShaping(as_vec_env(env), gamma=gamma)
    normalize = read_zoo_normalize(zoo_path, env_id)
    if normalize is not None:
        # The return whose scale divides the rewards is discounted as the learner's (rl-zoo's rule), overrides too.
        env = normalized_training_env(env, {**normalize, "gamma": gamma})
    return env
