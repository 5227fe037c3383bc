"""The run cache: a run's result is kept in ``<cache dir>/runs/<preset>/<run name>.json`` under a key of its inputs."""

from __future__ import annotations

import hashlib
import json
import os
from typing import Any

from benchmarks.runner.paths import ROOT
from benchmarks.runner.specs import RunSpec

#: Bumped when a cached result's format or meaning changes: older results are then redone.
RESULT_FORMAT = 3
#: The provenance of the call that made a run, kept with its result.
PROVENANCE_KEYS = ("commit", "command", "machine", "date")


def inputs_fingerprint(spec: RunSpec) -> str:
    """Hash of what decides a run's result besides the code: budget, method, env config, hyperparameter file."""
    key: tuple[Any, ...] = (RESULT_FORMAT, spec.budget, spec.definition)
    # Added after results were cached: in the key only where set, so those results stay valid.
    added = {name: value for name, value in
             (("overrides", spec.definition.overrides), ("env_config", spec.env_config),
              ("stages", spec.stage_inputs())) if value}  # fmt: skip
    digest = hashlib.sha256(repr((*key, added) if added else key).encode())
    if spec.definition.algo is not None:
        with open(os.path.join(ROOT, "zoo_configs", spec.zoo_set, f"{spec.definition.algo}.yml"), "rb") as file:
            digest.update(file.read())
    return digest.hexdigest()[:16]


def cache_path(spec: RunSpec, cache_dir: str) -> str:
    """Where the result of ``spec`` is cached."""
    return os.path.join(cache_dir, "runs", spec.preset, f"{spec.name}.json")


def load_cached(spec: RunSpec, cache_dir: str) -> dict[str, Any] | None:
    """The cached result of ``spec`` if one made with the same inputs is on disk, else None."""
    path = cache_path(spec, cache_dir)
    if not os.path.exists(path):
        return None
    with open(path) as file:
        cached = json.load(file)
    return cached if cached.get("inputs") == inputs_fingerprint(spec) else None


def load_all(specs: list[RunSpec], cache_dir: str) -> tuple[list[dict[str, Any]], list[RunSpec]]:
    """The cached results among ``specs`` (in their order) and the specs that have none yet."""
    cached = {spec: load_cached(spec, cache_dir) for spec in specs}
    return [r for r in cached.values() if r is not None], [spec for spec, r in cached.items() if r is None]


def store(spec: RunSpec, result: dict[str, Any], cache_dir: str, run_provenance: dict[str, str]) -> dict[str, Any]:
    """Cache a finished run with the commit, command, machine and date that made it (a killed call loses none)."""
    result = {**result, "inputs": inputs_fingerprint(spec), **{key: run_provenance[key] for key in PROVENANCE_KEYS}}
    path = cache_path(spec, cache_dir)
    os.makedirs(os.path.dirname(path), exist_ok=True)
    with open(path + ".tmp", "w") as file:
        json.dump(result, file)
    os.replace(path + ".tmp", path)  # no half-written result
    return result
