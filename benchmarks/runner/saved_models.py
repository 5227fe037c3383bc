"""The trained models that runs keep next to their cached results: loading one, and more episodes of it.

:func:`~benchmarks.runner.models.run` returns a trained model's ``model_zip`` (:func:`saved_model`);
:func:`~benchmarks.runner.cache.store` writes it to :func:`~benchmarks.runner.cache.model_path`.
"""

from __future__ import annotations

import io
import os
from typing import Any

from benchmarks.runner.cache import cache_path, load_cached, model_path
from benchmarks.runner.models import algorithm_kwargs, greedy_episodes, make_env
from benchmarks.runner.specs import RunSpec
from benchmarks.variants import algorithm_class


def saved_model(model: Any) -> bytes:
    """The bytes of ``model.save`` (SB3's zip: the parameters and hyperparameters, not the replay buffer)."""
    file = io.BytesIO()
    model.save(file)
    return file.getvalue()


def load_trained_model(spec: RunSpec, cache_dir: str) -> Any:
    """The trained model of ``spec``'s cached run, as it played its test episodes, on the CPU.

    :raises FileNotFoundError: no cached result of ``spec`` made with its current inputs, or one without a model
        (made before runs saved theirs); the message says how to get one
    :raises ValueError: ``spec``'s method needs no training
    """
    if spec.definition.algo is None:
        raise ValueError(f"{spec.name}: {spec.method} is a method without training, so it has no model to load.")
    result_file, model_file = cache_path(spec, cache_dir), model_path(spec, cache_dir)
    redo = f"run it again (python -m benchmarks.<benchmark> with the same preset and --results-dir {cache_dir})"
    if load_cached(spec, cache_dir) is None:
        raise FileNotFoundError(f"No result of {spec.name} with its current inputs at {result_file}: {redo}.")
    if not os.path.exists(model_file):
        raise FileNotFoundError(
            f"{result_file} has no saved model ({model_file}): the run was made before runs saved their models. "
            f"Delete {result_file} and {redo}."
        )
    kwargs, _, _ = algorithm_kwargs(spec)
    return algorithm_class(spec.definition.algo, kwargs).load(model_file, device="cpu")


def rescored_episodes(spec: RunSpec, cache_dir: str, seeds: Any) -> list[dict[str, float]]:
    """The greedy episodes at ``seeds`` of ``spec``'s saved model (:func:`load_trained_model`), on a fresh env.

    On the run's own test seeds this gives its ``test`` episodes again, except for a human that changes during
    training (:data:`~benchmarks.runner.models.CHANGING_HUMANS`), whose test episodes went on from where training
    left it.
    """
    _, env_kwargs, _ = algorithm_kwargs(spec)
    env = make_env(spec.theta, env_kwargs, spec.budget.env_id)
    return greedy_episodes(load_trained_model(spec, cache_dir), env, seeds)
