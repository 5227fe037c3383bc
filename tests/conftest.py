"""Fixtures shared by several test modules."""

import pytest
import torch as th

from benchmarks.runner import stats

#: The bootstraps' replications of a fresh process.
DEFAULT_BOOTSTRAP_REPS = stats.REPS


@pytest.fixture(scope="module")
def one_torch_thread():
    """Small networks on a small shared CPU: several torch threads only fight over the cores (up to 100x slower).

    Opt in with ``pytestmark = pytest.mark.usefixtures("one_torch_thread")``.
    """
    threads = th.get_num_threads()
    th.set_num_threads(1)
    yield
    th.set_num_threads(threads)


@pytest.fixture(autouse=True)
def fresh_bootstrap_reps():
    """Each test starts from a fresh process's bootstrap replications.

    A benchmark's ``main()`` run in-process sets them (``--bootstrap-reps``) for the whole process, as it should on
    the command line.
    """
    stats.REPS = DEFAULT_BOOTSTRAP_REPS
    yield
    stats.REPS = DEFAULT_BOOTSTRAP_REPS
