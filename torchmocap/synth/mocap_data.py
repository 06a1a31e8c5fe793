"""Where the BVH motion clips are: one rule for the tests, the scene scripts and the suite.

:func:`mocap_folder` picks, in this order, the folder it is given, the folder named by the
environment variable ``TORCHMOCAP_MOCAP_DIR``, and the short CMU clips packaged with
torchmocap (``torchmocap/synth/data/mocap/``, their licence notice beside them), so that a
checkout or an installed wheel works without any other folder. :func:`find_clip` turns a clip
name (``cmu_002_05`` or ``cmu_002_05.bvh``) into the file in that folder.
"""
from __future__ import annotations

import os
from pathlib import Path

__all__ = ["ENV_VAR", "PACKAGED_MOCAP", "mocap_folder", "list_clips", "find_clip"]

ENV_VAR = "TORCHMOCAP_MOCAP_DIR"
"""The environment variable naming a folder of ``*.bvh`` clips (e.g. the full CMU set)."""

PACKAGED_MOCAP = Path(__file__).resolve().parent / "data" / "mocap"
"""The clips installed with the package (8 CMU clips of 1.4-5 s)."""


def mocap_folder(folder=None) -> Path:
    """The folder of BVH clips: ``folder`` if given, else ``$TORCHMOCAP_MOCAP_DIR`` if set (and
    not empty), else :data:`PACKAGED_MOCAP`.

    Raises:
        FileNotFoundError: the chosen folder does not exist or holds no ``*.bvh`` file (the
            message names the folder and where it came from).
    """
    if folder is not None and str(folder) != "":
        path, origin = Path(folder), "the folder given"
    elif os.environ.get(ENV_VAR):
        path, origin = Path(os.environ[ENV_VAR]), f"${ENV_VAR}"
    else:
        path, origin = PACKAGED_MOCAP, "the packaged clips"
    if not path.is_dir():
        raise FileNotFoundError(f"{path}: no such folder ({origin})")
    if not any(path.glob("*.bvh")):
        raise FileNotFoundError(f"{path}: no .bvh files in this folder ({origin})")
    return path


def list_clips(folder=None) -> list[Path]:
    """The ``*.bvh`` files of :func:`mocap_folder` (``folder``), sorted by name."""
    return sorted(mocap_folder(folder).glob("*.bvh"))


def find_clip(name: str, folder=None) -> Path:
    """The file of clip ``name`` (``cmu_002_05`` or ``cmu_002_05.bvh``) in :func:`mocap_folder`.

    Raises:
        FileNotFoundError: no such clip there; the message lists the clips that are.
    """
    root = mocap_folder(folder)
    stem = name[:-4] if name.lower().endswith(".bvh") else name
    path = root / f"{stem}.bvh"
    if not path.is_file():
        known = ", ".join(p.stem for p in sorted(root.glob("*.bvh")))
        raise FileNotFoundError(f"{path}: no clip {stem!r} in {root} (clips there: {known})")
    return path
