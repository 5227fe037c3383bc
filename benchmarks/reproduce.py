r"""Redo one cached run of a benchmark from its spec and compare the result with the run cache's, field by field.

The run is redone the way the benchmark does it (a fresh worker process, :func:`~benchmarks.runner.executors.run_all`)
into a temporary folder; every field of the cached result (test and curve episodes, ``n_updates``, ``theta_hat``
...) must then be equal to the bit. Times and provenance are not compared; a field the cached run lacks (added to
results since) is listed but is no mismatch.

    python -m benchmarks.reproduce paper_table --preset quick --run adherence_dqn_theta0.5_seed0
    python -m benchmarks.reproduce dynamic_compliance --preset full --run \
        adherence_dqn_contextual_theta0.5_compliance-contextual_seed200

With ``--compare-dir DIR`` nothing is redone: every run of the preset cached in both ``--cache-dir`` and ``DIR``
(e.g. the preset run by two commits into two ``--results-dir`` folders) is compared, one line per run:

    python -m benchmarks.reproduce paper_table --preset quick --cache-dir before --compare-dir after

Exit status 0 when the run reproduces (every compared run), 1 when it does not (so ``git bisect run`` can use it).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
from collections.abc import Callable, Mapping
from typing import Any

from benchmarks.runner.cache import PROVENANCE_KEYS, UnusableCacheFile, cache_path, inputs_fingerprint, load_cached
from benchmarks.runner.executors import run_all
from benchmarks.runner.paths import RESULTS
from benchmarks.runner.provenance import provenance
from benchmarks.runner.specs import RunSpec

#: What differs between two runs of the same code and inputs: the times taken, where and when they ran, and the
#: saved model's hash (SB3's zip holds the time of writing and the machine).
NOT_COMPARED = frozenset(("seconds", "cpu_seconds", "train_seconds", "train_cpu_seconds", "inputs", "model_sha256",
                          *PROVENANCE_KEYS))  # fmt: skip
#: Why a run redone on another CPU need not reproduce (measured: docs/performance.md, "Reproducing the run cache").
MACHINE_NOTE = (
    "torch's CPU kernels are chosen by the CPU's instruction set, and a float rounded otherwise "
    "in one gradient step can flip a greedy action thousands of steps later; equality to the bit is expected on "
    "the same CPU kind only."
)
#: Differing fields printed before the rest is only counted.
SHOWN_DIFFERENCES = 20


def _paper_table() -> tuple[Mapping[str, Any], Callable[[str], list[RunSpec]]]:
    from benchmarks.paper_table import PRESETS, paper_table_specs

    return PRESETS, paper_table_specs


def _adherence_map() -> tuple[Mapping[str, Any], Callable[[str], list[RunSpec]]]:
    from benchmarks.adherence_map import MAP_PRESETS, map_specs

    return MAP_PRESETS, map_specs


def _dynamic_compliance() -> tuple[Mapping[str, Any], Callable[[str], list[RunSpec]]]:
    from benchmarks.runner.dynamic_runs import PRESETS, dynamic_specs

    return PRESETS, dynamic_specs


#: benchmark -> its (presets, preset name -> every run of the preset), imported only when asked for
BENCHMARKS: dict[str, Callable[[], tuple[Mapping[str, Any], Callable[[str], list[RunSpec]]]]] = {
    "paper_table": _paper_table,
    "adherence_map": _adherence_map,
    "dynamic_compliance": _dynamic_compliance,
}


def preset_runs(benchmark: str, preset: str) -> list[RunSpec]:
    """Every run of a benchmark's preset.

    :raises ValueError: an unknown benchmark or preset (the message lists the valid ones)
    """
    if benchmark not in BENCHMARKS:
        raise ValueError(f"Unknown benchmark {benchmark!r}: use one of {sorted(BENCHMARKS)}.")
    presets, preset_specs = BENCHMARKS[benchmark]()
    if preset not in presets:
        raise ValueError(f"{benchmark} has no preset {preset!r}: use one of {sorted(presets)}.")
    return preset_specs(preset)


def find_spec(benchmark: str, preset: str, run_name: str) -> RunSpec:
    """The spec of the run named ``run_name`` (its cache file's name without ``.json``) in a benchmark's preset.

    :raises ValueError: an unknown benchmark, preset or run name (the message lists the valid ones)
    """
    specs = {spec.name: spec for spec in preset_runs(benchmark, preset)}
    if run_name not in specs:
        raise ValueError(f"{benchmark}'s preset {preset!r} has no run {run_name!r}; its runs: {sorted(specs)}.")
    return specs[run_name]


def _same(cached: Any, redone: Any) -> bool:
    """Equal to the bit (a NaN equals a NaN; 1 and 1.0 differ, as their JSON does)."""
    if isinstance(cached, float) and isinstance(redone, float) and math.isnan(cached) and math.isnan(redone):
        return True
    return type(cached) is type(redone) and cached == redone


def differences(cached: Any, redone: Any, where: str = "") -> tuple[list[str], list[str]]:
    """The fields where ``redone`` differs from ``cached``, and those only ``redone`` has (as ``path: ...`` lines).

    Both are results as JSON reads them; the top-level fields of :data:`NOT_COMPARED` are skipped.
    """
    if isinstance(cached, dict) and isinstance(redone, dict):
        skipped = NOT_COMPARED if not where else frozenset()
        differing, added = [], []
        for key in [key for key in cached if key not in skipped]:
            path = f"{where}.{key}" if where else key
            if key not in redone:
                differing.append(f"{path}: {cached[key]!r} cached, missing in the redone run")
            else:
                inner = differences(cached[key], redone[key], path)
                differing += inner[0]
                added += inner[1]
        added += [f"{where}.{key}" if where else key for key in redone if key not in cached and key not in skipped]
        return differing, added
    if isinstance(cached, list) and isinstance(redone, list):
        if len(cached) != len(redone):
            return [f"{where}: {len(cached)} items cached, {len(redone)} redone"], []
        differing, added = [], []
        for index, (cached_item, redone_item) in enumerate(zip(cached, redone, strict=True)):
            inner = differences(cached_item, redone_item, f"{where}[{index}]")
            differing += inner[0]
            added += inner[1]
        return differing, added
    if _same(cached, redone):
        return [], []
    return [f"{where}: {cached!r} cached, {redone!r} redone"], []


def redo(spec: RunSpec, directory: str) -> dict[str, Any]:
    """Redo ``spec``'s run into the run cache at ``directory`` (as the benchmark would) and read it back as JSON."""
    run_all([spec], directory, 1, run_provenance=provenance())
    with open(cache_path(spec, directory)) as file:
        return json.load(file)


def reproduce(spec: RunSpec, cache_dir: str, redo_dir: str | None = None) -> tuple[dict[str, Any], dict[str, Any]]:
    """Redo ``spec``'s run: (its result cached in ``cache_dir``, the redone result), both as JSON reads them.

    :param redo_dir: the run cache the redone run goes to (None: a temporary folder, removed afterwards)
    :raises FileNotFoundError: no cached result of ``spec`` in ``cache_dir``
    :raises ValueError: the cached result was made with other inputs (its fingerprint is not the spec's)
    :raises UnusableCacheFile: the cached file cannot be used
    """
    path = cache_path(spec, cache_dir)
    cached = load_cached(spec, cache_dir)
    if cached is None:
        try:
            with open(path) as file:
                fingerprint = json.load(file).get("inputs")
        except FileNotFoundError:
            raise FileNotFoundError(f"No cached run at {path}: run the benchmark (or give --cache-dir).") from None
        raise ValueError(f"{path} was made with other inputs (fingerprint {fingerprint}, the spec's is "
                         f"{inputs_fingerprint(spec)}): it is not a result of this spec.")  # fmt: skip
    if redo_dir is not None:
        return cached, redo(spec, redo_dir)
    with tempfile.TemporaryDirectory(prefix="reproduce-") as directory:
        return cached, redo(spec, directory)


def compare_folders(specs: list[RunSpec], cache_dir: str, other_dir: str) -> list[tuple[str, str]]:
    """Each spec's (name, outcome) between the run caches ``cache_dir`` and ``other_dir``.

    Outcomes: ``match``, ``mismatch in N field(s)`` (the first differing field named), or ``only in <dir>`` /
    ``in neither`` for a run not cached with the spec's inputs in both.
    """
    outcomes = []
    for spec in specs:
        first, second = load_cached(spec, cache_dir), load_cached(spec, other_dir)
        if first is None or second is None:
            present = [directory for directory, result in ((cache_dir, first), (other_dir, second)) if result]
            outcomes.append((spec.name, f"only in {present[0]}" if present else "in neither"))
            continue
        differing, _ = differences(first, second)
        outcomes.append((spec.name, f"mismatch in {len(differing)} field(s), first {differing[0]}" if differing
                         else "match"))  # fmt: skip
    return outcomes


def seconds_in_both(specs: list[RunSpec], cache_dir: str, other_dir: str) -> dict[str, tuple[float, float]]:
    """For each folder, the wall and CPU seconds its runs took, summed over the runs cached in both.

    A run's seconds are its own (training and evaluation, as the runner records them), so the sums compare two
    codes' cost run by run also when a preset was made over several sessions (its cache resumed).
    """
    pairs = [(load_cached(spec, cache_dir), load_cached(spec, other_dir)) for spec in specs]
    pairs = [pair for pair in pairs if pair[0] is not None and pair[1] is not None]
    return {
        directory: (sum(pair[index]["seconds"] for pair in pairs), sum(pair[index]["cpu_seconds"] for pair in pairs))
        for index, directory in enumerate((cache_dir, other_dir))
    }


def main_compare(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """``--compare-dir``: compare every run of the preset in both folders; exit 1 on a mismatch."""
    try:
        if args.run:
            specs = [find_spec(args.benchmark, args.preset, args.run)]
        else:
            specs = preset_runs(args.benchmark, args.preset)
        outcomes = compare_folders(specs, args.cache_dir, args.compare_dir)
        seconds = seconds_in_both(specs, args.cache_dir, args.compare_dir)
    except (ValueError, UnusableCacheFile) as error:
        parser.error(str(error))
    for name, outcome in outcomes:
        print(f"{name}: {outcome}")
    compared = [outcome for _, outcome in outcomes if outcome == "match" or outcome.startswith("mismatch")]
    mismatches = [outcome for outcome in compared if outcome != "match"]
    print(f"{len(compared) - len(mismatches)} of {len(compared)} runs in both folders match "
          f"({len(outcomes) - len(compared)} of the preset's {len(outcomes)} not in both)")  # fmt: skip
    for directory, (wall, cpu) in seconds.items():
        print(f"{directory}: the runs in both took {wall:.0f} s of wall clock and {cpu:.0f} s of CPU")
    if mismatches or not compared:
        sys.exit(1)


def main(argv: list[str] | None = None) -> None:
    """Redo one run, print match or mismatch with the differing fields, and exit 0 (match) or 1 (mismatch)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("benchmark", help=f"one of {', '.join(sorted(BENCHMARKS))}")
    parser.add_argument("--preset", required=True, help="the benchmark's preset (e.g. quick)")
    parser.add_argument("--run", help="the run's name: its cache file's name without .json (required unless "
                        "--compare-dir, which compares every run of the preset without it)")  # fmt: skip
    parser.add_argument("--cache-dir", default=RESULTS, help="the run cache's folder (default: %(default)s)")
    parser.add_argument("--redo-dir", default=None,
                        help="keep the redone run in this run-cache folder (default: a temporary one)")  # fmt: skip
    parser.add_argument("--compare-dir", default=None,
                        help="redo nothing: compare the runs cached in --cache-dir with this folder's")  # fmt: skip
    args = parser.parse_args(argv)
    if args.compare_dir is not None:
        main_compare(parser, args)
        return
    if args.run is None:
        parser.error("--run is required (or --compare-dir to compare two run caches).")
    try:
        spec = find_spec(args.benchmark, args.preset, args.run)
        cached, redone = reproduce(spec, args.cache_dir, args.redo_dir)
    except (ValueError, FileNotFoundError, UnusableCacheFile) as error:
        parser.error(str(error))
    differing, added = differences(cached, redone)
    where = cache_path(spec, args.cache_dir)
    print(f"cached at {cached['commit']} on {cached['machine']}\nredone at {redone['commit']} on {redone['machine']}")
    if cached["machine"] != redone["machine"]:
        print(f"Another machine: {MACHINE_NOTE}")
    if added:
        print(f"Fields the cached run does not have (not compared): {', '.join(added)}")
    if not differing:
        print(f"match: {spec.name} redone equals {where} in every field")
        return
    print(f"mismatch: {spec.name} redone differs from {where} in {len(differing)} field(s):")
    print("\n".join(f"  {line}" for line in differing[:SHOWN_DIFFERENCES]))
    if len(differing) > SHOWN_DIFFERENCES:
        print(f"  ... and {len(differing) - SHOWN_DIFFERENCES} more")
    sys.exit(1)


if __name__ == "__main__":
    main()
