import os

import pytest

# Keep tests off the user's cache, but share one cache across the session (assets are content-addressed).
os.environ.setdefault("MIDAS_CACHE", os.path.join(os.path.dirname(__file__), "..", ".cache", "test"))
os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("TRANSFORMERS_OFFLINE", "1")


@pytest.fixture(autouse=True)
def _few_threads():
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:
        pass
    yield
