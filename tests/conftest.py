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


TINY_SCENES = {"wave": ("procedural:wave", "clean", 3), "turn": ("procedural:turn", "clean", 3)}
"""The small procedural scenes of the tracker and evaluation tests: (motion, level, seed)."""


def tiny_scene(tmp_path_factory, name):
    """A 1 s, 160 x 120 scene of ``TINY_SCENES``, rendered once per test session (shared by the
    test modules)."""
    from torchmocap.synth.scene import make_scene

    out = tmp_path_factory.getbasetemp() / "tiny_scenes" / name
    if not (out / "meta.yaml").is_file():
        motion, level, seed = TINY_SCENES[name]
        make_scene(motion, level, 1.0, seed, out, width=160, height=120)
    return out
