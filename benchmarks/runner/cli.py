"""The command line shared by the resumable benchmarks: their options, and running then reporting on the cache."""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Callable
from typing import Any

from benchmarks.runner import stats
from benchmarks.runner.cache import UnusableCacheFile, load_all
from benchmarks.runner.executors import EXECUTORS, run_all
from benchmarks.runner.paths import RESULTS, SCRATCH
from benchmarks.runner.provenance import provenance
from benchmarks.runner.specs import RunSpec


def count(text: str) -> int:
    """An argparse type: an integer of at least 1 (a number of workers, seeds, replications)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {value}")
    return value


def add_run_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of every resumable benchmark: parallelism, executor, bootstrap size, where results go."""
    parser.add_argument("--workers", type=count, default=os.cpu_count() or 1, help="parallel runs (default: cores)")
    parser.add_argument("--executor", choices=EXECUTORS, default="local",
                        help="local worker processes (default) or Ray tasks")  # fmt: skip
    parser.add_argument("--address", default=None,
                        help="Ray cluster address (e.g. auto or ray://host:10001); default: a local Ray")  # fmt: skip
    parser.add_argument("--bootstrap-reps", type=count, default=stats.REPS,
                        help="bootstrap replications of every CI (default: %(default)s)")  # fmt: skip
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--output", action="store_true", help=f"write the reports to the committed {RESULTS}")
    where.add_argument("--results-dir", default=None, help="write reports and the run cache to this folder")


def apply_run_arguments(args: argparse.Namespace) -> tuple[str, str]:
    """Apply the options of :func:`add_run_arguments` (the bootstrap size) and return (cache dir, output dir).

    The run cache stays in ``benchmarks/results/runs`` unless ``--results-dir`` is given, so a scratch call and a
    later ``--output`` share their runs; reports go to the scratch folder unless asked.
    """
    stats.REPS = args.bootstrap_reps
    if args.results_dir:
        directory = os.path.abspath(args.results_dir)
        return directory, directory
    return RESULTS, RESULTS if args.output else SCRATCH


def run_and_report(
    args: argparse.Namespace,
    to_run: list[RunSpec],
    all_specs: list[RunSpec],
    timing: Callable[[list[dict[str, Any]], list[RunSpec]], str],
    report: Callable[[str, list[dict[str, Any]], dict[str, str], str], str],
    estimate_only: bool = False,
) -> None:
    """The end of a resumable benchmark's ``main``: run ``to_run``, then report on every cached run of ``all_specs``.

    :param args: the parsed options of :func:`add_run_arguments`
    :param timing: ``(cached results, missing specs) -> text`` on the time taken and still needed
    :param report: ``(output dir, results, provenance, timing text) -> markdown``; it writes the report files
    :param estimate_only: run nothing, only report
    :raises SystemExit: at a cache file that cannot be used among the runs this call does not redo (it names the file
        and what to do)
    """
    cache_dir, output_dir = apply_run_arguments(args)
    started = time.perf_counter()
    run_provenance = provenance()  # the code that runs is the code at the start
    if not estimate_only:
        run_all(to_run, cache_dir, args.workers, args.executor, args.address, run_provenance)
    run_provenance["wall_seconds"] = f"{time.perf_counter() - started:.0f}"
    try:
        results, missing = load_all(list(dict.fromkeys(all_specs + to_run)), cache_dir)
    except UnusableCacheFile as error:  # of a run this call was not asked to do (a call that runs it redoes it)
        raise SystemExit(f"error: {error}") from error
    timing_text = timing(results, missing) if results else "No run yet."
    print(timing_text)
    if results:
        os.makedirs(output_dir, exist_ok=True)
        print(report(output_dir, results, run_provenance, timing_text))
        print(f"Reports in {output_dir}")
