"""The trained models that runs keep next to their cached results: loading one, and more episodes of it.

:func:`~benchmarks.runner.models.run` returns a trained model's ``model_zip`` (:func:`saved_model`);
:func:`~benchmarks.runner.cache.store` writes it to :func:`~benchmarks.runner.cache.model_path` and its sha256 into
the result (``model_sha256``), which ties the file to the result it was trained for.
"""

from __future__ import annotations

import hashlib
import io
import os
from collections.abc import Iterable

from stable_baselines3.common.base_class import BaseAlgorithm

from benchmarks.runner.cache import cache_path, load_cached, model_path
from benchmarks.runner.envs import CHANGING_HUMANS, make_env
from benchmarks.runner.models import algorithm_kwargs, greedy_episodes
from benchmarks.runner.specs import RunSpec
from benchmarks.variants import algorithm_class


def saved_model(model: BaseAlgorithm) -> bytes:
    """The bytes of ``model.save`` (SB3's zip: the parameters and hyperparameters, not the replay buffer).

    :param model: the trained model
    """
    file = io.BytesIO()
    model.save(file)
    return file.getvalue()


def load_trained_model(spec: RunSpec, cache_dir: str) -> BaseAlgorithm:
    """The trained model of ``spec``'s cached run, as it played its test episodes, on the CPU.

    :param spec: a run of :func:`~benchmarks.runner.models.run` (a learner; not a kind of run with its own stages)
    :param cache_dir: the run cache's folder (``--results-dir``; the committed one is ``benchmarks/results``)
    :raises ValueError: ``spec``'s method needs no training, or its kind of run keeps no model
    :raises FileNotFoundError: no cached result of ``spec`` made with its current inputs, or one without its model
    :raises ~benchmarks.runner.cache.UnusableCacheFile: the cached result is broken (it names the file)
    """
    if spec.definition.algo is None:
        raise ValueError(f"{spec.name}: {spec.method} is a method without training, so it has no model to load.")
    if type(spec).execute is not RunSpec.execute:
        raise ValueError(
            f"{spec.name} is a {type(spec).__name__}, whose runs keep no model (only those of "
            "benchmarks.runner.models.run do)."
        )
    result_file, model_file = cache_path(spec, cache_dir), model_path(spec, cache_dir)
    redo = (f"delete it and run the run again (its benchmark with preset {spec.preset!r} and --results-dir "
            f"{cache_dir})")  # fmt: skip
    result = load_cached(spec, cache_dir)
    if result is None:
        raise FileNotFoundError(f"No result of {spec.name} with its current inputs at {result_file}: run it.")
    if "model_sha256" not in result:
        raise FileNotFoundError(f"{result_file} keeps no model (made before runs saved theirs): {redo}.")
    if not os.path.exists(model_file):
        raise FileNotFoundError(f"{result_file}'s model {model_file} is missing: restore it, or {redo}.")
    with open(model_file, "rb") as file:
        model_zip = file.read()
    if hashlib.sha256(model_zip).hexdigest() != result["model_sha256"]:
        raise ValueError(f"{model_file} is not the model of {result_file} (another sha256): restore it, or {redo}.")
    kwargs, _, _ = algorithm_kwargs(spec)
    return algorithm_class(spec.definition.algo, kwargs).load(io.BytesIO(model_zip), device="cpu")  # the bytes checked


def rescored_episodes(spec: RunSpec, cache_dir: str, seeds: Iterable[int]) -> list[dict[str, float]]:
    """The greedy episodes at ``seeds`` of ``spec``'s saved model (:func:`load_trained_model`), on a fresh env.

    On the run's own test seeds this gives its ``test`` episodes again.

    :param spec: the run (see :func:`load_trained_model`)
    :param cache_dir: the run cache's folder
    :param seeds: the episodes' reset seeds
    :raises ValueError: the run's human changes during training (:data:`~benchmarks.runner.envs.CHANGING_HUMANS`):
        its test episodes met the human where training left it, which a fresh env cannot give again
    """
    _, env_kwargs, _ = algorithm_kwargs(spec)
    env = make_env(spec.theta, env_kwargs, spec.budget.env_id)
    compliance = getattr(getattr(env.unwrapped, "config", None), "compliance", None)
    if compliance in CHANGING_HUMANS:
        raise ValueError(
            f"{spec.name} trained with compliance {compliance!r}: its test episodes met that human where training "
            "left it, and a fresh env starts the human again; load the model (load_trained_model) and play it on "
            "an env of your own making."
        )
    return greedy_episodes(load_trained_model(spec, cache_dir), env, seeds)
