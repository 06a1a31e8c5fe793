"""The run manifest of ``summary.json`` (docs/formats.md §4.3): which inputs a run read, with
their hashes, so that a run folder says what it was made from.

Files (``calib.yaml``, ``subject.yaml``, ``meta.yaml``, the config file) are hashed whole
(SHA-256). Frames are fingerprinted cheaply: per camera folder the count, the first and last
names, a SHA-256 over every file's name and size, and a SHA-256 of the first and of the last
file's content (independent of modification times, so a copied sequence keeps its fingerprint);
a video by its size and a SHA-256 of its first and last MiB.
"""

from __future__ import annotations

import hashlib
from datetime import datetime, timezone
from pathlib import Path

__all__ = ["file_digest", "frames_fingerprint", "inputs_manifest", "run_manifest", "utc_now"]

_CHUNK = 1 << 20


def _sha256_file(path: Path, limit: int | None = None) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        if limit is None:
            for block in iter(lambda: fh.read(_CHUNK), b""):
                h.update(block)
        else:
            h.update(fh.read(limit))
    return h.hexdigest()


def file_digest(path) -> dict | None:
    """``{"path", "bytes", "sha256"}`` of a file, or None when it does not exist."""
    path = Path(path)
    if not path.is_file():
        return None
    return {"path": str(path), "bytes": path.stat().st_size, "sha256": _sha256_file(path)}


def _video_fingerprint(path: Path) -> dict:
    size = path.stat().st_size
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        h.update(fh.read(_CHUNK))
        if size > 2 * _CHUNK:
            fh.seek(size - _CHUNK)
        h.update(fh.read(_CHUNK))
    return {"video": str(path), "bytes": size, "sha256_first_last_mib": h.hexdigest()}


def _folder_fingerprint(folder: Path) -> dict:
    files = sorted(p for p in folder.iterdir() if p.is_file() and not p.name.startswith("."))
    listing = hashlib.sha256("".join(f"{p.name}\t{p.stat().st_size}\n" for p in files).encode())
    out = {"folder": str(folder), "count": len(files), "names_sizes_sha256": listing.hexdigest()}
    if files:
        out.update(first=files[0].name, last=files[-1].name, first_sha256=_sha256_file(files[0]),
                   last_sha256=_sha256_file(files[-1]))
    return out


def frames_fingerprint(seq_dir) -> dict:
    """``{"left": ..., "right": ...}``: the fingerprint (module docstring) of a sequence folder's
    ``left/`` and ``right/`` image folders or ``left.*`` / ``right.*`` videos (a side that has
    neither is left out)."""
    seq_dir = Path(seq_dir)
    out = {}
    for side in ("left", "right"):
        folder = seq_dir / side
        if folder.is_dir():
            out[side] = _folder_fingerprint(folder)
            continue
        videos = sorted(p for p in seq_dir.glob(f"{side}.*") if p.is_file())
        if videos:
            out[side] = _video_fingerprint(videos[0])
    return out


def inputs_manifest(sequence=None, video=None, calib=None, config_file=None) -> dict:
    """The ``inputs`` of a run's manifest.

    Args:
        sequence: a sequence folder (its ``calib.yaml``, ``subject.yaml``, ``meta.yaml`` and
            frames), or None.
        video: a side-by-side video, or None.
        calib: the ``--calib`` file of a video or live input (``subject.yaml`` beside it is
            hashed too), or None.
        config_file: the ``--config`` file, or None (the defaults).

    Returns:
        ``{"calib.yaml", "subject.yaml", "meta.yaml", "config_file", "frames"}``, each a
        :func:`file_digest` (None where the file does not exist or was not used); ``frames``
        a :func:`frames_fingerprint` or the video's fingerprint.
    """
    folder = Path(sequence) if sequence is not None and Path(sequence).is_dir() else None
    calib_path = Path(calib) if calib is not None else (folder / "calib.yaml" if folder else None)
    subject_dir = calib_path.parent if calib is not None else folder
    out = {
        "calib.yaml": file_digest(calib_path) if calib_path is not None else None,
        "subject.yaml": file_digest(subject_dir / "subject.yaml") if subject_dir is not None else None,
        "meta.yaml": file_digest(folder / "meta.yaml") if folder is not None else None,
        "config_file": file_digest(config_file) if config_file is not None else None,
    }
    if folder is not None:
        out["frames"] = frames_fingerprint(folder)
    elif video is not None and Path(video).is_file():
        out["frames"] = _video_fingerprint(Path(video))
    return out


def utc_now() -> str:
    """The time now, UTC, ISO 8601 to the second (the manifest's ``started_utc``, ``ended_utc``)."""
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def run_manifest(sequence: str, out_dir, frames_planned: int, inputs: dict, command=None) -> dict:
    """The manifest that opens a run's ``summary.json`` (docs/formats.md §4.3): the sequence, the
    start time, the command line (argv, or None), the inputs (:func:`inputs_manifest`), the hash
    of ``OUT/config.yaml`` (written before), the frames planned, and nothing done or finished yet."""
    return {"sequence": str(sequence), "started_utc": utc_now(), "ended_utc": None, "command": command,
            "inputs": inputs, "config_sha256": file_digest(Path(out_dir) / "config.yaml")["sha256"],
            "frames_planned": frames_planned, "frames_done": 0, "finished": False, "interrupted": False}
