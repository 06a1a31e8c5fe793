import os
from pathlib import Path

import pytest
import torch

torch.set_num_threads(min(2, os.cpu_count() or 1))

REPO = Path(__file__).resolve().parents[1]


def mocap_dir() -> Path:
    """The BVH folder of the tests: ``$TORCHMOCAP_MOCAP_DIR`` when set, else the full CMU folder
    beside the checkout when there, else the clips packaged with torchmocap (never None: the
    tests that use it run on every clone)."""
    from torchmocap.synth.mocap_data import ENV_VAR, mocap_folder

    full = REPO.parent / "shared" / "data" / "mocap"
    if not os.environ.get(ENV_VAR) and full.is_dir() and any(full.glob("*.bvh")):
        return full
    return mocap_folder()


@pytest.fixture
def one_thread():
    """Torch on one thread for the test (results that must not depend on the thread count, and
    timing-free runs beside other jobs); the earlier count restored afterwards."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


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


def fixed_colours_config(folder: Path) -> str:
    """A configuration file with ``tracker.learn_colors: false``, for CLI tests on frames with
    nobody in them (with the colour search on, a sequence that ends without a shirt found is an
    error naming the colours tool)."""
    from torchmocap.config import TrackConfig, replace_path, save_config

    path = Path(folder) / "fixed_colours.yaml"
    save_config(replace_path(TrackConfig(), "tracker.learn_colors", False), path)
    return str(path)
