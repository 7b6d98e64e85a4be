import os

import pytest
import torch

# Only the tests of the compiled step loops build them (they set DSVB_NATIVE=1): every other test, and every
# command a test starts in a process of its own, runs the same loops in Python.
os.environ.setdefault("DSVB_NATIVE", "0")
# Tiny test networks: one thread is many times faster than two on a 2-core box (the commands read it too).
os.environ.setdefault("OMP_NUM_THREADS", "1")


@pytest.fixture(autouse=True, scope="session")
def _one_thread():
    # Tiny test networks: one intra-op thread is many times faster than two on a 2-core box.
    torch.set_num_threads(1)
    yield
