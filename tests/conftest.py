"""Shared fixtures."""

import pytest
import torch


@pytest.fixture
def one_torch_thread():
    """Small networks: one intra-op thread is faster, and does not spin against other work on
    a busy 2-core machine. Modules opt in with ``pytestmark = usefixtures("one_torch_thread")``."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)
