import os
from pathlib import Path

import pytest
import torch

torch.set_num_threads(min(2, os.cpu_count() or 1))

REPO = Path(__file__).resolve().parents[1]


def mocap_dir() -> Path | None:
    """The CMU BVH folder (``shared/data/mocap`` beside the checkout) or None when absent."""
    env = os.environ.get("TORCHMOCAP_MOCAP_DIR")
    candidates = [Path(env)] if env else []
    candidates += [REPO.parent / "shared" / "data" / "mocap"]
    for c in candidates:
        if c.is_dir() and any(c.glob("*.bvh")):
            return c
    return None


@pytest.fixture
def generator():
    return torch.Generator().manual_seed(0)
