import pytest
import torch


@pytest.fixture(autouse=True, scope="session")
def _one_thread():
    # Tiny test networks: one intra-op thread is many times faster than two on a 2-core box.
    torch.set_num_threads(1)
    yield
