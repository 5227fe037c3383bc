"""The benchmarks' run cache: a file it cannot use is named and its run redone, never a crash or a silent count.

Tiny fake results stand in for runs (the executor is replaced by one that makes them in this process), so these
tests take no training.
"""

import argparse
import json
import math
import os
import re

import pytest

from benchmarks.paper_table import comparisons
from benchmarks.runner import executors, provenance, stats
from benchmarks.runner.cache import cache_path, load_cached, store
from benchmarks.runner.cli import add_run_arguments, run_and_report
from benchmarks.runner.executors import run_all
from benchmarks.runner.specs import PAPER_THETA, TINY_BUDGET, driver_alone_specs, make_specs
from benchmarks.runner.tables import tidy_table

PROVENANCE = {"commit": "abc1234", "command": "pytest", "machine": "test", "date": "today"}
SEEDS = (0, 1, 2)
COMPARED = ("baseline", "regular_dqn", "adherence_dqn")


def specs():
    specs = driver_alone_specs("fake", TINY_BUDGET)
    for method in COMPARED[1:]:
        specs += make_specs("fake", TINY_BUDGET, method, [PAPER_THETA], SEEDS)
    return specs


def fake_result(spec, test_return=None):
    """A result in the shape of `run`'s, with test returns that tell the runs apart (unless given)."""
    value = spec.seed + (10.0 if spec.method == "adherence_dqn" else 0.0) if test_return is None else test_return
    episode = {"return": value, "travel_time": 30.0, "crashed": 0.0}
    return {
        "spec": {"method": spec.method, "theta": spec.theta, "seed": spec.seed, "zoo_set": spec.zoo_set},
        "n_timesteps": 200,
        "curve": [{"timesteps": 200, "episodes": [dict(episode, **{"return": float(spec.seed)})]}],
        "test": [episode, dict(episode)],
        "n_updates": 150,
        "train_seconds": 1.0,
        "train_cpu_seconds": 1.0,
        "seconds": 2.0,
        "cpu_seconds": 2.0,
    }


@pytest.fixture
def redone(monkeypatch):
    """Replace the worker processes by fake runs in this process; the list names the runs redone."""
    names = []

    def local_runs(missing, n_workers):
        for index, spec in missing:
            names.append(spec.name)
            yield index, fake_result(spec)

    monkeypatch.setattr(executors, "_local_runs", local_runs)
    return names


@pytest.fixture
def cache(tmp_path):
    """A cache holding every run of :func:`specs`."""
    for spec in specs():
        store(spec, fake_result(spec), str(tmp_path), PROVENANCE)
    return tmp_path


def stored(path):
    with open(path) as file:
        return json.load(file)


def truncated(path):
    text = open(path).read()
    return text[: len(text) // 2]


CORRUPTIONS = {
    "truncated JSON": truncated,
    "empty file": lambda path: "",
    "a JSON list": lambda path: json.dumps([stored(path)]),
    "an object without test": lambda path: json.dumps({k: v for k, v in stored(path).items() if k != "test"}),
    "a test return that is a string": lambda path: json.dumps(
        {**stored(path), "test": [{**episode, "return": "1.5"} for episode in stored(path)["test"]]}
    ),
    # A run's results broken: every test return NaN (json writes NaN), or no test episode at all.
    "every test return NaN": lambda path: json.dumps(
        {**stored(path), "test": [{**episode, "return": math.nan} for episode in stored(path)["test"]]}
    ),
    "an empty test list": lambda path: json.dumps({**stored(path), "test": []}),
}


@pytest.mark.parametrize("corruption", CORRUPTIONS)
def test_an_unusable_cache_file_is_named_and_its_run_redone_and_the_report_counts_the_runs_it_used(
    corruption, cache, redone, monkeypatch
):
    monkeypatch.setattr(stats, "REPS", 100)
    broken = next(spec for spec in specs() if spec.method == "regular_dqn" and spec.seed == 1)
    path = cache_path(broken, str(cache))
    text = CORRUPTIONS[corruption](path)
    with open(path, "w") as file:
        file.write(text)

    with pytest.warns(UserWarning, match=f"{re.escape(path)}.*redone"):
        results = run_all(specs(), str(cache), 1, run_provenance=PROVENANCE)
    assert redone == [broken.name]  # that run only; the file is replaced by the new result
    assert load_cached(broken, str(cache))["test"][0]["return"] == broken.seed

    runs = tidy_table(results, baseline_thetas=(PAPER_THETA,))
    lines = comparisons(runs, COMPARED, PAPER_THETA)
    returns = stats.run_scores(runs, "return", method="regular_dqn", split="test")
    assert len(returns) == len(SEEDS) and all(map(math.isfinite, returns))
    assert any(f"(n = {len(SEEDS)} and {len(SEEDS)} seeds)" in line for line in lines)


@pytest.mark.parametrize("corruption", ["truncated JSON", "every test return NaN"])
def test_a_report_only_call_stops_at_an_unusable_file_naming_it_and_what_to_do(corruption, cache, redone, monkeypatch):
    monkeypatch.setattr(stats, "REPS", 100)
    broken = specs()[1]
    path = cache_path(broken, str(cache))
    text = CORRUPTIONS[corruption](path)
    with open(path, "w") as file:
        file.write(text)
    parser = argparse.ArgumentParser()
    add_run_arguments(parser)
    args = parser.parse_args(["--results-dir", str(cache), "--workers", "1"])

    with pytest.raises(SystemExit, match=f"{re.escape(path)}.*[Dd]elete it"):
        run_and_report(args, [], specs(), lambda *_: "", lambda *_: "", estimate_only=True)
    assert redone == [] and open(path).read() == text


def test_a_fresh_run_with_broken_results_stops_the_call_naming_its_file(tmp_path, monkeypatch):
    nan_runs = lambda missing, n_workers: ((index, fake_result(spec, math.nan)) for index, spec in missing)  # noqa: E731
    monkeypatch.setattr(executors, "_local_runs", nan_runs)
    (spec,) = make_specs("fake", TINY_BUDGET, "regular_dqn", [PAPER_THETA], [0])
    with pytest.raises(RuntimeError, match=f"{re.escape(cache_path(spec, str(tmp_path)))}.*return"):
        run_all([spec], str(tmp_path), 1, run_provenance=PROVENANCE)
    assert os.path.exists(cache_path(spec, str(tmp_path)))  # kept, to be looked at; redone by the next call


@pytest.mark.parametrize("option", ["--bootstrap-reps", "--workers"])
def test_counts_below_one_are_refused_with_the_allowed_range(option, capsys):
    parser = argparse.ArgumentParser()
    add_run_arguments(parser)
    with pytest.raises(SystemExit) as exit_info:
        parser.parse_args([option, "0"])
    assert exit_info.value.code == 2
    assert f"argument {option}: must be an integer >= 1, got 0" in capsys.readouterr().err


def test_an_unreachable_ray_address_fails_at_once_with_what_to_do():
    pytest.importorskip("ray")
    (spec,) = make_specs("fake", TINY_BUDGET, "regular_dqn", [PAPER_THETA], [0])
    # Port 1 of this machine: nothing listens there, so the connection is refused at once.
    with pytest.raises(ConnectionError, match="127.0.0.1:1.*no Ray cluster answers"):
        run_all([spec], "/nonexistent", 1, executor="ray", address="127.0.0.1:1", run_provenance=PROVENANCE)


def test_a_run_started_in_another_checkout_records_whose_code_it_ran(tmp_path, monkeypatch):
    """An editable install imports the env package from its own folder: the commit of a worktree would not be it."""
    checkout = os.path.realpath(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    assert "not of this checkout" not in provenance.provenance()["commit"]  # the tests run this checkout's code
    monkeypatch.setattr(provenance, "ROOT", str(tmp_path))  # as if started in a worktree at tmp_path
    commit = provenance.provenance()["commit"]
    for folder in ("sb3_adherence", "envs"):
        assert f"(code of {os.path.join(checkout, folder)}, not of this checkout)" in commit
