"""Pairing the files of ``left/`` and ``right/`` by the frame number in their names
(docs/formats.md §1.2).

The frame number of a file is the last run of digits in its name without the suffix
(``000123.png`` -> 123, ``frame_12.jpg`` -> 12, ``left_0007.png`` -> 7, ``cam1_0042.png`` -> 42),
so unpadded names sort as numbers (0, 1, 2, ..., 10) and the two folders need not share a prefix.
A left and a right file with the same number form one stereo frame. The numbers run from the
smallest to the largest found in either folder, and stereo frame ``i`` has the number
``first + i``.

Without ``allow_gaps`` every number in that range needs a file in both folders: a gap, a number
in one folder only, or a right/ folder numbered with an offset from left/ is an error naming the
first offending file. A constant offset (right/ from 000001, left/ from 000000) is not paired by
position: the numbers are the only record of which images were taken together, and an offset is
as well explained by one camera having lost its first frame and the other its last (positional
pairing would then pair images taken a frame apart: at 30 fps a hand at 2 m/s moves 67 mm
between them, which the stereo cues read as depth) as by two counters started apart; the
message says so, and renaming one folder is a one-line fix. With ``allow_gaps`` a number missing
in one or both folders becomes a stereo frame marked missing.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from torchmocap.sources.base import SequenceError

__all__ = ["FramePairs", "frame_number", "number_files", "pair_by_number"]

_DIGITS = re.compile(r"(\d+)(?!.*\d)")


def frame_number(path: Path) -> int:
    """The frame number in a file name: the last run of digits of its stem.

    Raises:
        SequenceError: the name has no digits.
    """
    m = _DIGITS.search(path.stem)
    if m is None:
        raise SequenceError(f"{path}: no frame number in the file name (frames are paired by the number in their "
                            f"names, e.g. 000012.png or frame_12.png; move other images out of {path.parent.name}/)")
    return int(m.group(1))


def number_files(files: list[Path]) -> dict[int, Path]:
    """``{frame number: file}`` sorted by number.

    Raises:
        SequenceError: a name without a number, or two files with one number (``1.png`` and
            ``001.png``, ``000001.png`` and ``000001.jpg``).
    """
    out: dict[int, Path] = {}
    for path in sorted(files):
        n = frame_number(path)
        if n in out:
            raise SequenceError(f"{path}: frame number {n} again (also {out[n].name}): one file per frame number")
        out[n] = path
    return dict(sorted(out.items()))


@dataclass(frozen=True)
class FramePairs:
    """The stereo frames of two image folders, in order.

    Attributes:
        numbers: the frame number of each stereo frame (``first + i``).
        left, right: the file of each frame, None where ``allow_gaps`` let a number through
            that the folder lacks.
    """

    numbers: list[int]
    left: list[Path | None]
    right: list[Path | None]

    @property
    def incomplete(self) -> list[int]:
        """Positions of the frames that lack a file in either folder."""
        return [i for i, (a, b) in enumerate(zip(self.left, self.right)) if a is None or b is None]


def _offset(left: dict[int, Path], right: dict[int, Path]) -> int | None:
    """The constant c with right numbers = left numbers + c (c != 0), else None."""
    if len(left) != len(right) or not left:
        return None
    c = next(iter(right)) - next(iter(left))
    if c != 0 and all(b - a == c for a, b in zip(left, right)):
        return c
    return None


MAX_GAP_FRAMES = 100_000
"""The largest gap in the frame numbering that is taken as lost frames (an hour at 30 Hz);
a larger jump means the numbers are not frame numbers."""


def pair_by_number(ldir: Path, rdir: Path, left_files: list[Path], right_files: list[Path],
                   allow_gaps: bool = False) -> FramePairs:
    """Pair the left and right files by frame number (the module docstring gives the rules).

    Raises:
        SequenceError: a name without a number or a number twice (:func:`number_files`); without
            ``allow_gaps`` also a gap in the numbering, a number in one folder only, or an offset
            between the folders, naming the first offending file.
    """
    left, right = number_files(left_files), number_files(right_files)
    first = min(next(iter(left)), next(iter(right)))
    last = max(next(reversed(left)), next(reversed(right)))
    known = np.array(sorted({*left, *right}))
    jumps = np.diff(known)
    if len(jumps) and jumps.max() > MAX_GAP_FRAMES:  # before a range of that size is built
        k = int(jumps.argmax())
        a, b = int(known[k]), int(known[k + 1])
        both = {**right, **left}
        raise SequenceError(f"{both[b]}: the frame numbers jump from {a} ({both[a].name}) to {b}, a gap of "
                            f"{b - a - 1} frames (over {MAX_GAP_FRAMES}, even with --allow-gaps): are the numbers "
                            f"time stamps? rename the files 000000, 000001, ... in capture order")
    numbers = list(range(first, last + 1))
    pairs = FramePairs(numbers, [left.get(n) for n in numbers], [right.get(n) for n in numbers])
    if allow_gaps or not pairs.incomplete:
        return pairs
    counts = f"(left/ has {len(left)} frames numbered {next(iter(left))}-{next(reversed(left))}, right/ has " \
             f"{len(right)} numbered {next(iter(right))}-{next(reversed(right))})"
    hint = "--allow-gaps tracks such frames as missing"
    c = _offset(left, right)
    if c is not None:
        a, b = next(iter(left.values())), next(iter(right.values()))
        raise SequenceError(f"{b}: right/ is numbered from {next(iter(right))} but left/ from {next(iter(left))} "
                            f"({a.name}): every right number is the left number {c:+d}. Frames are paired by number, "
                            f"not by position: if the cameras count from different starts, renumber one folder; if "
                            f"one camera lost its first frame and the other its last, {hint}")
    n = numbers[pairs.incomplete[0]]
    lf, rf = left.get(n), right.get(n)
    if lf is not None or rf is not None:
        have, other = (lf, rdir) if lf is not None else (rf, ldir)
        raise SequenceError(f"{have}: frame number {n} has no image in {other}/ {counts}: every frame needs both "
                            f"images ({hint})")
    both = {**right, **left}
    before, after = max(k for k in both if k < n), min(k for k in both if k > n)
    raise SequenceError(f"{both[after]}: the frame numbers jump from {before} ({both[before].name}) to {after}: "
                        f"frames {n}-{after - 1} are missing in both folders ({hint})")
