"""Running the missing runs of a benchmark in parallel: worker processes on this machine, or Ray tasks."""

from __future__ import annotations

import multiprocessing
import socket
import warnings
from collections.abc import Iterator
from typing import Any

from benchmarks.runner.cache import UnusableCacheFile, cache_path, load_cached, result_problem, store
from benchmarks.runner.paths import ROOT
from benchmarks.runner.provenance import provenance
from benchmarks.runner.specs import RunSpec

EXECUTORS = ("local", "ray")
#: Seconds a Ray cluster's address may take to accept a connection (``ray.init`` alone retries for minutes).
RAY_CONNECT_TIMEOUT_S = 10


def run_all(
    specs: list[RunSpec],
    cache_dir: str,
    n_workers: int,
    executor: str = "local",
    address: str | None = None,
    run_provenance: dict[str, str] | None = None,
) -> list[dict[str, Any]]:
    """Results of ``specs`` in their order: cached ones loaded, the others run in parallel and cached as they finish.

    A cache file that cannot be used (:func:`~benchmarks.runner.cache.load_cached`) is named in a warning and its
    run redone (the file replaced).

    :param executor: ``"local"``: worker processes on this machine; ``"ray"``: Ray tasks (one CPU each) on the
        cluster at ``address``, or on a local Ray instance of ``n_workers`` CPUs when ``address`` is None. Results
        come back to this process, which caches them, so the cache and resume are the same for both.
    :raises RuntimeError: when runs finished with broken results (stored all the same, to be looked at), after
        every run has finished
    """
    from tqdm import tqdm

    if executor not in EXECUTORS:
        raise ValueError(f"Unknown executor {executor!r}: use one of {EXECUTORS}.")
    run_provenance = run_provenance or provenance()
    results: dict[int, dict[str, Any]] = {}
    for index, spec in enumerate(specs):
        try:
            cached = load_cached(spec, cache_dir)
        except UnusableCacheFile as error:
            reason = f"{error.path} cannot be used ({error.reason})"
            warnings.warn(f"{reason}: the run is redone, the file replaced.", stacklevel=2)
            cached = None
        if cached is not None:
            results[index] = cached
    missing = [(index, spec) for index, spec in enumerate(specs) if index not in results]
    print(f"{len(results)} of {len(specs)} runs cached, {len(missing)} to do")
    broken = []
    with tqdm(total=len(specs), initial=len(results), desc="runs", unit="run") as progress:
        if missing:
            finished = _ray_runs(missing, n_workers, address) if executor == "ray" else _local_runs(missing, n_workers)
            for index, result in finished:
                results[index] = store(specs[index], result, cache_dir, run_provenance)
                if problem := result_problem(result):
                    broken.append(f"{cache_path(specs[index], cache_dir)} ({problem})")
                progress.update()
    if broken:
        raise RuntimeError(f"{len(broken)} run(s) finished with results no report may use: " + "; ".join(broken))
    return [results[index] for index in range(len(specs))]


def _indexed_run(indexed_spec: tuple[int, RunSpec]) -> tuple[int, dict[str, Any]]:
    """The spec's run that returns the spec's index, so results can arrive in any order."""
    index, spec = indexed_spec
    return index, spec.execute()


def _local_runs(missing: list[tuple[int, RunSpec]], n_workers: int) -> Iterator[tuple[int, dict[str, Any]]]:
    context = multiprocessing.get_context("spawn")  # no torch state shared with the workers
    with context.Pool(min(n_workers, len(missing))) as pool:
        yield from pool.imap_unordered(_indexed_run, missing)


def _ray_runs(
    missing: list[tuple[int, RunSpec]], n_workers: int, address: str | None
) -> Iterator[tuple[int, dict[str, Any]]]:
    try:
        import ray
    except ImportError as error:
        raise ImportError('--executor ray needs Ray: pip install -e ".[cluster]"') from error

    # Workers import the benchmarks package from the repository root (and sb3_adherence, installed); on a cluster
    # every node needs this checkout at the same path with the package installed (a shared filesystem or image).
    runtime_env = {"env_vars": {"PYTHONPATH": ROOT, "OMP_NUM_THREADS": "1"}}
    started_here = not ray.is_initialized()
    if started_here:
        if address:
            _check_ray_address(address)
            ray.init(address=address, runtime_env=runtime_env)
        else:
            ray.init(num_cpus=n_workers, include_dashboard=False, runtime_env=runtime_env)
    try:
        remote_run = ray.remote(num_cpus=1)(_indexed_run)
        pending = [remote_run.remote(indexed_spec) for indexed_spec in missing]
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            yield ray.get(done[0])
    finally:
        if started_here:
            ray.shutdown()


def _check_ray_address(address: str) -> None:
    """Fail at once, saying what to do, where no Ray cluster answers at ``address`` (``ray.init`` retries ~2 min).

    ``auto`` is resolved as ``ray.init`` resolves it; a Ray Client address (``ray://``) is left to Ray's own few tries.

    :raises ConnectionError: nothing accepts a connection there within :data:`RAY_CONNECT_TIMEOUT_S`
    """
    from ray._private.services import canonicalize_bootstrap_address  # what ray.init connects to

    if address.startswith("ray://"):
        return
    resolved = canonicalize_bootstrap_address(address)  # raises ConnectionError for auto without a cluster
    if resolved is None:  # "local": ray.init starts one
        return
    host, _, port = resolved.rpartition(":")
    try:
        socket.create_connection((host, int(port)), timeout=RAY_CONNECT_TIMEOUT_S).close()
    except (OSError, ValueError) as error:
        raise ConnectionError(
            f"--address {address}: no Ray cluster answers at {resolved} within {RAY_CONNECT_TIMEOUT_S} s ({error}). "
            "Start one there (ray start --head), give the address of a running one, or leave --address out for a "
            "local Ray."
        ) from error
