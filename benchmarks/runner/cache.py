"""The run cache: a run's result is kept in ``<cache dir>/runs/<preset>/<run name>.json`` under a key of its inputs.

A trained run's model is kept next to it, ``<run name>.zip`` (SB3's ``save``; ``AdherenceDQN.load`` or ``DQN.load``
reads it, :func:`~benchmarks.runner.saved_models.load_trained_model` finds it for a spec).

A file that cannot be used (not a JSON object, or a result with a missing entry or an episode without a finite
return) never reaches a report: :func:`load_cached` raises :class:`UnusableCacheFile` naming it, and the caller
redoes the run (:func:`~benchmarks.runner.executors.run_all`, which replaces the file) or stops (a report-only
call). A file made with other inputs is redone and replaced without a word.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from collections.abc import Callable
from typing import IO, Any

from benchmarks.runner.paths import ROOT
from benchmarks.runner.specs import ENV_ID, RunSpec

#: Bumped when a cached result's format or meaning changes: older results are then redone.
RESULT_FORMAT = 3
#: The provenance of the call that made a run, kept with its result.
PROVENANCE_KEYS = ("commit", "command", "machine", "date")
#: What every reader of a result needs, besides its episodes: of every result, and of a run's (or stage's) record.
RESULT_KEYS = ("spec", "n_timesteps", "seconds", "cpu_seconds")
RECORD_KEYS = ("spec", "n_timesteps", "curve", "test", "n_updates")


class UnusableCacheFile(Exception):
    """A run-cache file that is there but cannot be used (not an object of JSON, or a broken result).

    :param path: the file
    :param reason: what is wrong with it
    """

    def __init__(self, path: str, reason: str) -> None:
        super().__init__(f"The run-cache file {path} cannot be used ({reason}). Delete it to redo the run.")
        self.path, self.reason = path, reason


def inputs_fingerprint(spec: RunSpec) -> str:
    """Hash of what decides a run's result besides the code: budget, method, env config, hyperparameter file."""
    key: tuple[Any, ...] = (RESULT_FORMAT, spec.budget, spec.definition)
    # Added after results were cached: in the key only where set, so those results stay valid.
    added = {name: value for name, value in
             (("overrides", spec.definition.overrides), ("env_config", spec.env_config),
              ("stages", spec.stage_inputs()), ("recommender", spec.definition.recommender),
              ("rollouts", spec.definition.rollouts),
              ("rollout_standard_errors", spec.definition.rollout_standard_errors),
              ("default_rule", spec.definition.default_rule), ("rule_margin", spec.definition.rule_margin),
              ("keep_best", spec.budget.keep_best),
              ("method_env_config", spec.definition.env_config),
              ("route_potential", spec.definition.route_potential),
              ("route_kept", spec.definition.route_kept),
              ("ttc_unchecked", not spec.definition.ttc_checked),
              ("env_id", spec.budget.env_id if spec.budget.env_id != ENV_ID else None)) if value}  # fmt: skip
    digest = hashlib.sha256(repr((*key, added) if added else key).encode())
    if spec.definition.algo is not None:
        with open(os.path.join(ROOT, "zoo_configs", spec.zoo_set, f"{spec.definition.algo}.yml"), "rb") as file:
            digest.update(file.read())
    return digest.hexdigest()[:16]


def cache_path(spec: RunSpec, cache_dir: str) -> str:
    """Where the result of ``spec`` is cached."""
    return os.path.join(cache_dir, "runs", spec.preset, f"{spec.name}.json")


def model_path(spec: RunSpec, cache_dir: str) -> str:
    """Where the trained model of ``spec``'s cached run is kept (SB3's zip; its sha256 is in the result)."""
    return cache_path(spec, cache_dir).removesuffix(".json") + ".zip"


def _write_atomically(path: str, write: Callable[[IO[Any]], object], mode: str) -> None:
    """Write ``path`` by ``write(file)`` into a temporary file renamed over it: never a half-written file.

    :param path: the file
    :param write: writes the content to the open file
    :param mode: the mode to open the temporary file with (``"w"`` or ``"wb"``)
    """
    with open(path + ".tmp", mode) as file:
        write(file)
    os.replace(path + ".tmp", path)


def _episodes_problem(where: str, episodes: Any) -> str | None:
    """What is wrong with a list of episodes that a report averages (None: nothing): none, or a return not finite."""
    if not isinstance(episodes, list) or not episodes:
        return f"{where} holds no episode ({episodes!r})"
    for index, episode in enumerate(episodes):
        value = episode.get("return") if isinstance(episode, dict) else None
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            return f"{where} episode {index}'s return is {value!r}, not a finite number"
    return None


def _record_problem(record: Any, prefix: str = "") -> str | None:
    """What is wrong with a run's (or a stage's, ``prefix`` naming it) record of episodes (None: nothing)."""
    if not isinstance(record, dict):
        return f"{prefix}a {type(record).__name__}, not an object"
    if missing := [key for key in RECORD_KEYS if key not in record]:
        return f"{prefix}no {', '.join(missing)}"
    if not isinstance(record["curve"], list):
        return f"{prefix}curve is not a list"
    for index, point in enumerate(record["curve"]):
        if not isinstance(point, dict):
            return f"{prefix}curve point {index} is not an object"
        if problem := _episodes_problem(f"{prefix}curve point {index}", point.get("episodes")):
            return problem
    return _episodes_problem(f"{prefix}test", record["test"])


def result_problem(result: Any) -> str | None:
    """What keeps a result out of every report (None: nothing): a missing entry, or an episode without a finite return.

    A result of several stages (``stages``, e.g. the structural edge's) is checked stage by stage.
    """
    if not isinstance(result, dict):
        return f"a JSON {type(result).__name__}, not an object"
    if missing := [key for key in RESULT_KEYS if key not in result]:
        return f"no {', '.join(missing)}"
    if "stages" not in result:
        return _record_problem(result)
    if not isinstance(result["stages"], list) or not result["stages"]:
        return "stages is not a non-empty list"
    for index, stage in enumerate(result["stages"]):
        if problem := _record_problem(stage, f"stage {index}: "):
            return problem
    return None


def load_cached(spec: RunSpec, cache_dir: str) -> dict[str, Any] | None:
    """The cached result of ``spec`` if one made with the same inputs is on disk, else None (redo the run).

    :raises UnusableCacheFile: the file is there but is not a JSON object, has no inputs fingerprint, or its
        result is broken (:func:`result_problem`)
    """
    path = cache_path(spec, cache_dir)
    if not os.path.exists(path):
        return None
    try:
        with open(path) as file:
            cached = json.load(file)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        empty = os.path.getsize(path) == 0
        raise UnusableCacheFile(path, "empty" if empty else f"not JSON ({error})") from error
    if not isinstance(cached, dict):
        raise UnusableCacheFile(path, f"a JSON {type(cached).__name__}, not an object")
    if "inputs" not in cached:
        raise UnusableCacheFile(path, "no inputs fingerprint")
    if cached["inputs"] != inputs_fingerprint(spec):
        return None  # made with other inputs: redone, and replaced
    if problem := result_problem(cached):
        raise UnusableCacheFile(path, problem)
    return cached


def load_all(specs: list[RunSpec], cache_dir: str) -> tuple[list[dict[str, Any]], list[RunSpec]]:
    """The cached results among ``specs`` (in their order) and the specs that have none yet.

    :raises UnusableCacheFile: at the first file of ``specs`` that cannot be used (:func:`load_cached`)
    """
    cached = {spec: load_cached(spec, cache_dir) for spec in specs}
    return [r for r in cached.values() if r is not None], [spec for spec, r in cached.items() if r is None]


def store(spec: RunSpec, result: dict[str, Any], cache_dir: str, run_provenance: dict[str, str]) -> dict[str, Any]:
    """Cache a finished run with the commit, command, machine and date that made it (a killed call loses none).

    A result's ``model_zip`` (the trained model's bytes) goes to :func:`model_path` and its sha256 into the result
    (``model_sha256``), which ties the file to this result; a result without one leaves no older model beside it.
    """
    result = {**result, "inputs": inputs_fingerprint(spec), **{key: run_provenance[key] for key in PROVENANCE_KEYS}}
    model_zip, model_file = result.pop("model_zip", None), model_path(spec, cache_dir)
    path = cache_path(spec, cache_dir)
    os.makedirs(os.path.dirname(path), exist_ok=True)
    if model_zip is not None:
        result["model_sha256"] = hashlib.sha256(model_zip).hexdigest()
        _write_atomically(model_file, lambda file: file.write(model_zip), "wb")
    elif os.path.exists(model_file):
        os.remove(model_file)
    _write_atomically(path, lambda file: json.dump(result, file), "w")
    return result
