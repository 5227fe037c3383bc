"""Running the missing runs of a benchmark in parallel: worker processes on this machine, or Ray tasks."""

from __future__ import annotations

import multiprocessing
from collections.abc import Iterator
from typing import Any

from benchmarks.runner.cache import load_cached, store
from benchmarks.runner.paths import ROOT
from benchmarks.runner.provenance import provenance
from benchmarks.runner.specs import RunSpec

EXECUTORS = ("local", "ray")


def run_all(
    specs: list[RunSpec],
    cache_dir: str,
    n_workers: int,
    executor: str = "local",
    address: str | None = None,
    run_provenance: dict[str, str] | None = None,
) -> list[dict[str, Any]]:
    """Results of ``specs`` in their order: cached ones loaded, the others run in parallel and cached as they finish.

    :param executor: ``"local"``: worker processes on this machine; ``"ray"``: Ray tasks (one CPU each) on the
        cluster at ``address``, or on a local Ray instance of ``n_workers`` CPUs when ``address`` is None. Results
        come back to this process, which caches them, so the cache and resume are the same for both.
    """
    from tqdm import tqdm

    if executor not in EXECUTORS:
        raise ValueError(f"Unknown executor {executor!r}: use one of {EXECUTORS}.")
    run_provenance = run_provenance or provenance()
    results: dict[int, dict[str, Any]] = {}
    for index, spec in enumerate(specs):
        cached = load_cached(spec, cache_dir)
        if cached is not None:
            results[index] = cached
    missing = [(index, spec) for index, spec in enumerate(specs) if index not in results]
    with tqdm(total=len(specs), initial=len(results), desc="runs", unit="run") as progress:
        if missing:
            finished = _ray_runs(missing, n_workers, address) if executor == "ray" else _local_runs(missing, n_workers)
            for index, result in finished:
                results[index] = store(specs[index], result, cache_dir, run_provenance)
                progress.update()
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
