"""Autouse fixture for the filter tests (import it into a test module to activate it)."""

import pytest
import torch


@pytest.fixture(autouse=True)
def single_thread():
    """Run these small-tensor tests single-threaded: on the shared 2-core machine every op above
    torch's parallel grain (32k elements) otherwise waits a scheduler slice for the second thread
    while other processes hold the cores (one anneal_beta call: 1 ms -> 600 ms at load 7)."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)
