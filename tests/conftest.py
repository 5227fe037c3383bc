"""Fixtures shared by several test modules."""

import pytest
import torch as th


@pytest.fixture(scope="module")
def one_torch_thread():
    """Small networks on a small shared CPU: several torch threads only fight over the cores (up to 100x slower).

    Opt in with ``pytestmark = pytest.mark.usefixtures("one_torch_thread")``.
    """
    threads = th.get_num_threads()
    th.set_num_threads(1)
    yield
    th.set_num_threads(threads)
