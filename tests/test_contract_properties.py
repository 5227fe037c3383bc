"""Property-based tests of the info contract: any valid step info parses, any malformed value is a clear error."""

import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sb3_adherence import AdherenceInfoError
from sb3_adherence.contract import (
    EXECUTED_ACTION,
    NEXT_BASELINE_PROBS,
    PROBS_SUM_ATOL,
    REQUIRED_KEYS,
    parse_step_infos,
)

ACTION_KEYS = REQUIRED_KEYS  # every required key holds an action
FAST = settings(max_examples=150, deadline=None)


@st.composite
def distributions(draw, n_actions):
    """A distribution as an env may give it: float32 or float64, array, list or tuple, sum off by rounding."""
    weights = draw(st.lists(st.floats(0.0, 1.0), min_size=n_actions, max_size=n_actions).filter(lambda w: sum(w) > 0))
    dtype = draw(st.sampled_from([np.float32, np.float64]))
    probs = (np.array(weights) / np.sum(weights)).astype(dtype)
    container = draw(st.sampled_from([np.asarray, list, tuple]))
    return container(probs.tolist() if container is not np.asarray else probs)


@st.composite
def valid_infos(draw, n_actions):
    action = st.integers(0, n_actions - 1)
    recommended, baseline, next_baseline = draw(action), draw(action), draw(action)
    # An integer of any kind numpy or Python gives, or a one-element array.
    as_kind = draw(st.sampled_from([int, np.int64, np.int32, lambda a: np.array([a])]))
    info = {
        "recommended_action": as_kind(recommended),
        "baseline_action": as_kind(baseline),
        "executed_action": as_kind(draw(st.sampled_from([recommended, baseline]))),
        "next_baseline_action": as_kind(next_baseline),
        "unrelated_key": draw(st.text(max_size=3)),
    }
    if draw(st.booleans()):
        info[NEXT_BASELINE_PROBS] = draw(distributions(n_actions))
    return info


@FAST
@given(st.integers(1, 6).flatmap(lambda n: st.tuples(st.just(n), st.lists(valid_infos(n), min_size=1, max_size=4))))
def test_any_valid_info_parses_into_the_same_values(case):
    n_actions, infos = case
    steps = parse_step_infos(infos, n_actions)
    for env_index, info in enumerate(infos):
        assert steps.recommended_actions[env_index] == np.asarray(info["recommended_action"]).item()
        assert steps.executed_actions[env_index] == np.asarray(info["executed_action"]).item()
        assert steps.has_probs[env_index] == (NEXT_BASELINE_PROBS in info)
        row = steps.next_baseline_probs[env_index].astype(np.float64)
        assert abs(row.sum() - 1.0) < 1e-6 and row.min() >= 0.0
        if NEXT_BASELINE_PROBS in info:
            np.testing.assert_allclose(row, np.asarray(info[NEXT_BASELINE_PROBS], dtype=np.float64), atol=1e-6)
        else:
            assert row[steps.next_baseline_actions[env_index]] == 1.0


def bad_actions(n_actions):
    return st.one_of(
        st.integers(max_value=-1),
        st.integers(min_value=n_actions),
        st.floats(allow_nan=True).filter(lambda x: not (np.isfinite(x) and x == int(x) and 0 <= x < n_actions)),
        st.booleans(),
        st.text(max_size=4),
        st.none(),
        st.lists(st.integers(0, n_actions - 1), min_size=2, max_size=3),
        st.dictionaries(st.text(max_size=2), st.integers(), min_size=1, max_size=2),
    )


def bad_probs(n_actions):
    good = np.full(n_actions, 1.0 / n_actions)
    return st.one_of(
        st.lists(st.floats(0, 1), max_size=6).filter(lambda p: len(p) != n_actions),  # wrong length
        st.floats(0, 1).map(lambda x: good + np.eye(n_actions)[0] * (PROBS_SUM_ATOL * 10 + x)),  # sum > 1
        st.sampled_from([np.nan, np.inf, -np.inf, -0.5]).map(lambda x: np.r_[x, good[1:]]),  # not a distribution
        st.just([str(p) for p in good]),  # strings
        st.just(" ".join(str(p) for p in good)),
        st.just({str(i): p for i, p in enumerate(good)}),  # a dict
        st.just([good[0], list(good[1:])]),  # ragged
        st.just([good.tolist()]),  # nested
        st.just([True] + [False] * (n_actions - 1)),  # bools
    )


@FAST
@given(st.data())
def test_any_malformed_value_is_an_error_naming_the_key_and_the_env(data):
    n_actions = data.draw(st.integers(2, 5))
    infos = data.draw(st.lists(valid_infos(n_actions), min_size=1, max_size=3))
    env_index = data.draw(st.integers(0, len(infos) - 1))
    key = data.draw(st.sampled_from([*ACTION_KEYS, NEXT_BASELINE_PROBS]))
    bad = data.draw(bad_probs(n_actions) if key == NEXT_BASELINE_PROBS else bad_actions(n_actions))
    infos[env_index] = {**infos[env_index], key: bad}
    # Only the first malformed env is named; make it the one edited.
    with pytest.raises(AdherenceInfoError, match=re.escape(f"info[{key!r}] of env {env_index}")):
        parse_step_infos(infos, n_actions)


@FAST
@given(st.data())
def test_any_missing_key_is_named(data):
    n_actions = data.draw(st.integers(1, 4))
    info = data.draw(valid_infos(n_actions))
    removed = data.draw(st.sets(st.sampled_from(REQUIRED_KEYS), min_size=1))
    with pytest.raises(AdherenceInfoError, match="lacks") as error:
        parse_step_infos([{key: value for key, value in info.items() if key not in removed}], n_actions)
    assert all(repr(key) in str(error.value) for key in removed)


@FAST
@given(st.integers(3, 6).flatmap(lambda n: st.tuples(st.just(n), valid_infos(n))), st.data())
def test_an_executed_action_neither_recommended_nor_baseline_is_an_error(case, data):
    n_actions, info = case
    chosen = {np.asarray(info["recommended_action"]).item(), np.asarray(info["baseline_action"]).item()}
    impossible = data.draw(st.sampled_from(sorted(set(range(n_actions)) - chosen)))
    with pytest.raises(AdherenceInfoError, match=re.escape(f"info[{EXECUTED_ACTION!r}] of env 0 is {impossible}")):
        parse_step_infos([{**info, EXECUTED_ACTION: impossible}], n_actions)
