"""Output folders that never mix or destroy data (docs/formats.md §4, §6).

An output folder (``OUT``) is refused when it is a file, when it is an input sequence folder or
lies inside one (``--out SEQ/truth`` would overwrite the ground truth), and when it holds the
files of another run, unless ``overwrite``: then that run's files, and only those (the names
the commands write; never a file they do not know), are removed before anything is written.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Callable, Iterable

__all__ = ["RUN_FILES", "RUN_FOLDERS", "RUN_INPUT_FILES", "REFINED_DIR", "EVALUATION_FILES", "OutputFolderError",
           "check_output_folder", "guard_export_target", "owned_files", "prepare_output_folder"]

RUN_FILES = ("poses.csv", "joints.csv", "summary.json", "config.yaml", "subject.yaml", "overlay.mp4",
             "motion.bvh", "joints.trc", "joints.c3d", "joints_wide.csv", "joints.json")
"""The files a track run (and the exports of it) write into OUT (docs/formats.md §4, §5)."""

RUN_FOLDERS = {"maps": re.compile(r"\d{6}_(gradient|shirt|skin)\.png"),
               "plots": re.compile(r"(dofs|skeleton)\.(png|mp4|gif)")}
"""Folders of a run, with the names of the files written into them (``--debug-maps``, the plots
export)."""

REFINED_DIR = "refined"
"""``track --refine trajectory``'s refined run inside OUT (a run folder of its own)."""

RUN_INPUT_FILES = ("poses.csv", "joints.csv", "summary.json", "config.yaml", "subject.yaml")
"""The run files that the exports read (an export may never replace them)."""

EVALUATION_FILES = ("results.json", "results.csv", "results.md", "config.yaml", "per_joint.png")
"""The files of ``python -m torchmocap.evaluate`` in its OUT, besides ``error_over_time_*.png``
and the run folders ``runs/<sequence>/run<r>/`` (docs/formats.md §6)."""

_ERROR_PLOT = re.compile(r"error_over_time_.+\.png")
_RUN_DIR = re.compile(r"run\d+")


class OutputFolderError(ValueError):
    """An output folder that would mix a new run with another one's files or with the inputs."""


def _run_files(folder: Path) -> list[Path]:
    """The files of a track run found in ``folder`` (plain files of :data:`RUN_FILES`, and the
    known names inside :data:`RUN_FOLDERS`)."""
    found = [folder / name for name in RUN_FILES if (folder / name).is_file()]
    for sub, pattern in RUN_FOLDERS.items():
        if (folder / sub).is_dir():
            found += sorted(p for p in (folder / sub).iterdir() if p.is_file() and pattern.fullmatch(p.name))
    if (folder / REFINED_DIR).is_dir():  # track --refine trajectory: a run of its own inside the run
        found += _run_files(folder / REFINED_DIR)
    return found


def guard_export_target(target, run_folder, inputs: Iterable = ()) -> None:
    """Refuse an export file that would replace one of the run's own files (what every export
    reads) or land inside an input sequence (its truth/ included).

    Raises:
        OutputFolderError: naming the target and why.
    """
    target, run_folder = Path(target).resolve(), Path(run_folder).resolve()
    if target.parent == run_folder and target.name in RUN_INPUT_FILES:
        raise OutputFolderError(f"--output {target}: is the run's own {target.name}, which every export reads; "
                                f"choose another --output")
    for seq in inputs:
        if seq is not None and Path(seq).is_dir() and _inside(target, Path(seq).resolve()):
            raise OutputFolderError(f"--output {target}: is inside the sequence folder {seq}; choose another --output")


def owned_files(out, kind: str = "run") -> list[Path]:
    """The files in ``out`` that a command of ``kind`` writes: ``run`` (``track``: the run
    files) or ``evaluation`` (``evaluate``: its results, plots and ``runs/*/run*/`` folders)."""
    out = Path(out)
    if not out.is_dir():
        return []
    if kind == "run":
        return _run_files(out)
    if kind != "evaluation":
        raise ValueError(f"kind must be 'run' or 'evaluation', got {kind!r}")
    found = [out / name for name in EVALUATION_FILES if (out / name).is_file()]
    found += sorted(p for p in out.iterdir() if p.is_file() and _ERROR_PLOT.fullmatch(p.name))
    runs = out / "runs"
    if runs.is_dir():
        for seq_dir in sorted(p for p in runs.iterdir() if p.is_dir()):
            for run_dir in sorted(p for p in seq_dir.iterdir() if p.is_dir() and _RUN_DIR.fullmatch(p.name)):
                found += _run_files(run_dir)
    return found


def _inside(path: Path, folder: Path) -> bool:
    return path == folder or folder in path.parents


def _describe(files: list[Path], out: Path) -> str:
    names = sorted({str(p.relative_to(out)).split("/")[0] + ("/" if p.parent != out else "") for p in files})
    return ", ".join(names[:6]) + (", ..." if len(names) > 6 else "")


def _remove(files: list[Path], out: Path) -> None:
    """Delete ``files``, then the folders under ``out`` that this left empty."""
    for p in files:
        p.unlink()
    for folder in sorted({q for p in files for q in p.parents if _inside(q, out) and q != out},
                         key=lambda q: len(q.parts), reverse=True):
        try:
            folder.rmdir()  # only when empty: a user's file in maps/ keeps the folder
        except OSError:
            pass


def check_output_folder(out, inputs: Iterable = (), overwrite: bool = False, kind: str = "run") -> list[Path]:
    """The checks of :func:`prepare_output_folder`, changing nothing: returns the files that
    ``overwrite`` would remove.

    Raises:
        OutputFolderError: as :func:`prepare_output_folder`.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise OutputFolderError(f"--out {out}: is a file, not a folder; choose a folder with --out")
    real = out.resolve()
    for seq in inputs:
        seq = Path(seq)
        if seq.is_dir() and _inside(real, seq.resolve()):
            where = "is the input folder" if real == seq.resolve() else f"is inside the input folder {seq}"
            raise OutputFolderError(f"--out {out}: {where}; writing there would mix the outputs with the "
                                    f"sequence's files (its truth/ included): choose a folder outside it with --out")
    files = owned_files(out, kind)
    if files and not overwrite:
        what = "another run" if kind == "run" else "another evaluation"
        raise OutputFolderError(f"--out {out}: holds {what} ({_describe(files, out)}); pass --overwrite to "
                                f"replace it (its files are removed first) or choose another --out")
    return files


def prepare_output_folder(out, inputs: Iterable = (), overwrite: bool = False, kind: str = "run",
                          log: Callable[[str], None] | None = None) -> list[Path]:
    """Check that ``out`` may receive a new run of ``kind`` (see :func:`owned_files`); with
    ``overwrite`` remove the earlier run's files first; create the folder.

    Args:
        out: the output folder.
        inputs: the input sequence folders (``out`` may not be one of them or inside one;
            inputs that are not folders are ignored).
        overwrite: remove another run's files instead of refusing.
        log: told what was removed (None: silent).

    Returns:
        the removed files (empty without ``overwrite`` or when there were none).

    Raises:
        OutputFolderError: ``out`` is a file, is or lies inside an input folder, or holds another
            run and ``overwrite`` is False.
    """
    out = Path(out)
    files = check_output_folder(out, inputs, overwrite, kind)
    if files:
        _remove(files, out)
        if log is not None:
            log(f"--overwrite: removed {len(files)} file(s) of the earlier {kind} in {out}/ "
                f"({_describe(files, out)})")
    out.mkdir(parents=True, exist_ok=True)
    return files
