"""benchmarks.reproduce: a run made and then redone from its spec matches its cached result; any change is named."""

import json
import math

import pytest

from benchmarks import reproduce
from benchmarks.runner.cache import cache_path, store
from benchmarks.runner.provenance import provenance

pytestmark = pytest.mark.usefixtures("one_torch_thread")

#: The tiny dynamic-compliance preset's cheapest trained run (150 steps, gradient steps from step 50, one episode).
BENCHMARK, PRESET, RUN = "dynamic_compliance", "tiny", "adherence_dqn_theta0.5_compliance-contextual_seed200"


def arguments(cache_dir):
    return [BENCHMARK, "--preset", PRESET, "--run", RUN, "--cache-dir", str(cache_dir)]


def test_a_cached_run_redone_matches_and_a_tampered_value_is_named(tmp_path, capsys, monkeypatch):
    spec = reproduce.find_spec(BENCHMARK, PRESET, RUN)
    store(spec, spec.execute(), str(tmp_path), provenance())  # made in this process, redone in a worker process
    reproduce.main(arguments(tmp_path))
    assert "match: " in capsys.readouterr().out

    path = cache_path(spec, str(tmp_path))
    with open(path) as file:
        made = json.load(file)
    tampered = json.loads(json.dumps(made))
    tampered["test"][0]["return"] += 1e-9
    tampered["n_updates"] += 1
    with open(path, "w") as file:
        json.dump(tampered, file)
    monkeypatch.setattr(reproduce, "redo", lambda spec, directory: made)  # the redone run is the one made above
    with pytest.raises(SystemExit) as stopped:
        reproduce.main(arguments(tmp_path))
    assert stopped.value.code == 1
    out = capsys.readouterr().out
    assert "mismatch: " in out and "in 2 field(s)" in out
    assert f"test[0].return: {tampered['test'][0]['return']!r} cached, {made['test'][0]['return']!r} redone" in out
    assert f"n_updates: {tampered['n_updates']} cached, {made['n_updates']} redone" in out


def test_differences_name_each_field_to_the_bit():
    cached = {"n_updates": 10, "theta_hat": 0.5, "curve": [{"episodes": [{"return": 1.0}]}], "nan": math.nan,
              "seconds": 1.0, "commit": "abc"}  # fmt: skip
    assert reproduce.differences(cached, json.loads(json.dumps(cached))) == ([], [])
    redone = {"n_updates": 10.0, "theta_hat": 0.5 + 2**-53, "curve": [{"episodes": [{"return": 1.0}, {}]}],
              "nan": math.nan, "seconds": 9.0, "commit": "def", "new_field": 1}  # fmt: skip
    differing, added = reproduce.differences(cached, redone)
    assert differing == [
        "n_updates: 10 cached, 10.0 redone",
        f"theta_hat: 0.5 cached, {0.5 + 2**-53!r} redone",
        "curve[0].episodes: 1 items cached, 2 redone",
    ]
    assert added == ["new_field"]  # times and provenance are not compared
    assert reproduce.differences({"theta_hat": 0.5}, {}) == (["theta_hat: 0.5 cached, missing in the redone run"], [])


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["paper", "--preset", "quick", "--run", "x"], "Unknown benchmark 'paper': use one of ['adherence_map', "),
        (["paper_table", "--preset", "fast", "--run", "x"], "no preset 'fast': use one of ['paper', 'quick', 'smoke']"),
        (["paper_table", "--preset", "quick", "--run", "dqn_seed0"], "no run 'dqn_seed0'; its runs: ['adherence_dqn_"),
    ],
)
def test_bad_names_are_refused_with_the_valid_ones(argv, message, capsys):
    with pytest.raises(SystemExit) as stopped:
        reproduce.main(argv)
    assert stopped.value.code == 2
    assert message in capsys.readouterr().err


def test_a_missing_or_foreign_cached_run_is_refused(tmp_path, capsys):
    with pytest.raises(SystemExit):
        reproduce.main(arguments(tmp_path))
    assert "No cached run at " in capsys.readouterr().err
    spec = reproduce.find_spec(BENCHMARK, PRESET, RUN)
    path = cache_path(spec, str(tmp_path))
    store(spec, {"test": []}, str(tmp_path), provenance())
    with open(path) as file:
        foreign = {**json.load(file), "inputs": "0123456789abcdef"}
    with open(path, "w") as file:
        json.dump(foreign, file)
    with pytest.raises(SystemExit):
        reproduce.main(arguments(tmp_path))
    assert "was made with other inputs (fingerprint 0123456789abcdef" in capsys.readouterr().err


def test_two_run_caches_are_compared_run_by_run(tmp_path, capsys):
    spec = reproduce.find_spec(BENCHMARK, PRESET, RUN)
    before, after = tmp_path / "before", tmp_path / "after"
    result = spec.execute()
    for directory in (before, after):
        store(spec, result, str(directory), provenance())
    argv = [BENCHMARK, "--preset", PRESET, "--cache-dir", str(before), "--compare-dir", str(after)]
    reproduce.main(argv)
    out = capsys.readouterr().out
    assert f"{RUN}: match" in out and "1 of 1 runs in both folders match" in out
    assert "in neither" in out  # the preset's other runs, cached nowhere
    for directory in (before, after):  # the one run's own seconds (the same result in both)
        assert f"{directory}: the runs in both took {result['seconds']:.0f} s of wall clock and " \
               f"{result['cpu_seconds']:.0f} s of CPU" in out

    path = cache_path(spec, str(after))
    with open(path) as file:
        changed = json.load(file)
    changed["theta_hat"] += 1e-12
    with open(path, "w") as file:
        json.dump(changed, file)
    with pytest.raises(SystemExit) as stopped:
        reproduce.main(argv)
    assert stopped.value.code == 1
    assert f"{RUN}: mismatch in 1 field(s), first theta_hat: " in capsys.readouterr().out
