"""The shirt and skin colours of a sequence, learned from its first frames.

``learn_image_line(left, right, imaging, person_problem, depth_edges)`` returns an image line
whose intervals show the person, and a note saying which colour it took. The candidates, in order
of preference:

1. the automatic learning (``imaging.colors.learn_colors``) when its shirt hue lies in the
   configured shirt interval;
2. the configured shirt interval, with the skin learned beside it (a wood panel or poster
   taken for the shirt by the automatic learning);
3. the other candidate shirt regions of the image (``imaging.colors.shirt_candidates``): the
   person wears a shirt of another colour.

Each must show a person to start on, by the tracker's own start-up test (``Tracker.person_in``,
``tracking.evidence.person_problem``): its shirt mask has a region of human size in both
images, at a depth in range, with consistent disparity, and a face blob above it. A candidate that
triangulates behind the cameras, and shows a person by the same test once the two images are
swapped, says the images are swapped (``CamerasSwapped``: a shirt-coloured region matched to
another region of the other image, in clutter, triangulates behind the cameras too, but its
swapped images show nobody); none left raises ``ShirtNotFound``, whose message names the
colours tool. With the pair's depth edges (``blobs.depth_edges``; ``tracker.init_depth_jump_px``
> 0) every shirt region, the one the skin is learned beside included, stops
where the depth jumps: in clutter of the shirt's colour the shirt and the wall behind it are
otherwise one region, whose top is no collar.
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import numpy as np
import torch

from torchmocap.imaging import ImageLine, ImagingConfig
from torchmocap.imaging.colors import ColorError, learn_colors, learn_skin_for_shirt, shirt_candidates
from torchmocap.imaging.hsi import hue_in_interval
from torchmocap.tracking.evidence import CamerasSwapped, ShirtNotFound, swapped_message

__all__ = ["hue_name", "learn_image_line"]

_HUE_NAMES = ((15, "red"), (45, "orange"), (70, "yellow"), (165, "green"), (195, "cyan"), (260, "blue"),
              (295, "violet"), (340, "magenta"), (360, "red"))


def hue_name(h_min: float, h_max: float) -> str:
    """A colour word for a hue interval (deg; ``h_min > h_max`` wraps through 0)."""
    mid = 0.5 * (h_min + h_max) if h_min <= h_max else (0.5 * (h_min + h_max + 360.0)) % 360.0
    return next(name for end, name in _HUE_NAMES if mid < end)


def _overlaps(shirt_hsi, configured) -> bool:
    h_lo, h_hi = shirt_hsi[:2]
    mid = torch.tensor([h_lo, h_hi, 0.5 * (h_lo + h_hi) if h_lo <= h_hi else (0.5 * (h_lo + h_hi + 360)) % 360])
    return bool(hue_in_interval(mid, *configured[:2]).any())


def _fmt(iv) -> str:
    return str(tuple(round(float(v), 3) for v in iv))


def learn_image_line(left: np.ndarray, right: np.ndarray, imaging: ImagingConfig,
                     person_problem: Callable, depth_edges: np.ndarray | None = None) -> tuple[ImageLine, str]:
    """An image line with the colour intervals of the person in ``left``/``right`` (uint8 RGB
    ``[H, W, 3]``; see the module docstring) and a note saying which shirt colour it took.

    Args:
        imaging: the configured image line (its ``shirt_hsi`` is preferred when it shows a person).
        person_problem: ``(maps [C, 1, H, W] each, depth_edges [2, H, W] or None) -> (problem or
            None, ShirtAnchor or None)``: why the maps of a candidate's image line show no person
            to start on (the tracker's own start-up test, ``Tracker.person_in``), and the shirt
            region measured.
        depth_edges: optional ``[2, H, W]`` bool depth edges of the pair (``blobs.depth_edges``),
            which keep each candidate's shirt region apart from clutter of its colour behind it.
    Raises:
        CamerasSwapped: a candidate's shirt region triangulates behind the cameras.
        ShirtNotFound: no candidate shows a person.
    """
    stereo = np.stack((left, right))
    reasons, swapped = [], None
    left_edges = None if depth_edges is None else depth_edges[0]

    def shows_person(shirt, skin) -> ImageLine | None:
        nonlocal swapped
        line = ImageLine(dataclasses.replace(imaging, shirt_hsi=tuple(shirt), skin_hsi=tuple(skin)), backend="opencv")
        problem, anchor = person_problem(line(stereo), depth_edges)
        if anchor is not None and anchor.depth_mm < 0 and swapped is None:
            # the swapped test runs uncut: the depth edges were matched in the given order
            if person_problem(line(np.ascontiguousarray(stereo[::-1])), None)[0] is None:
                swapped = anchor  # the images swapped show the person: the cameras are swapped
        if problem is not None:
            reasons.append(f"{hue_name(*shirt[:2])} {_fmt(shirt[:2])}: {problem}")
            return None
        return ImageLine(line.config)

    def done(line: ImageLine, how: str) -> tuple[ImageLine, str]:
        c = line.config
        return line, (f"shirt colour: {hue_name(*c.shirt_hsi[:2])} ({how}); shirt_hsi {_fmt(c.shirt_hsi)}, "
                      f"skin_hsi {_fmt(c.skin_hsi)}")

    configured = imaging.shirt_hsi
    try:
        learned = learn_colors(left, imaging=imaging, depth_edges=left_edges)
    except ColorError:
        learned = None
    if learned is not None and _overlaps(learned.shirt_hsi, configured):
        line = shows_person(learned.shirt_hsi, learned.skin_hsi)
        if line is not None:
            return done(line, "the configured colour, learned from the first frame")
    try:
        skin = learn_skin_for_shirt(left, configured, imaging, left_edges)
        line = shows_person(configured, skin)
        if line is not None:
            return done(line, "the configured interval, the skin learned from the first frame")
    except ColorError as exc:
        reasons.append(f"the configured {hue_name(*configured[:2])} {_fmt(configured[:2])}: {exc}")
    try:
        candidates = shirt_candidates(left, imaging, left_edges)
    except ColorError as exc:
        reasons.append(str(exc))
        candidates = []
    for cand in candidates:
        if _overlaps(cand.shirt_hsi, configured):
            continue  # tried above
        line = shows_person(cand.shirt_hsi, cand.skin_hsi)
        if line is not None:
            return done(line, f"not the configured {hue_name(*configured[:2])}: found in the image")
    if swapped is not None:
        raise CamerasSwapped(swapped_message(swapped))
    raise ShirtNotFound("; ".join(dict.fromkeys(reasons)) or "no candidate shirt region")
