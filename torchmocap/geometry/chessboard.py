"""Chessboard views: the board's corner points, corner detection, and image lists.

A board is given by its **inner** corners (columns, rows), OpenCV's ``patternSize``, and the
side of one square in mm. Corners are found with ``cv2.findChessboardCorners`` (OpenCV's
default flags, adaptive threshold and normalised image) and refined with ``cv2.cornerSubPix``;
they are listed row by row, in the order of :func:`board_points`.
"""

from __future__ import annotations

import glob
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import cv2
import numpy as np

from torchmocap.geometry.calib_io import CalibrationError

__all__ = ["IMAGE_SUFFIXES", "BoardViews", "board_points", "find_corners", "list_images", "list_image_pairs",
           "detect_boards", "read_views", "pattern_text"]

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


def pattern_text(pattern: tuple[int, int]) -> str:
    """``"9x6 inner corners"``: how messages name a board."""
    return f"{pattern[0]}x{pattern[1]} inner corners"


def board_points(pattern: tuple[int, int], square_mm: float) -> np.ndarray:
    """``[P, 3]`` float32 inner corners in the board frame (mm), row by row: (i s, j s, 0)."""
    c, r = pattern
    jj, ii = np.mgrid[0:r, 0:c]
    pts = np.stack((ii.ravel(), jj.ravel(), np.zeros(c * r)), axis=1) * float(square_mm)
    return pts.astype(np.float32)


def _grey(image: np.ndarray) -> np.ndarray:
    if image.ndim == 3:
        return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    return image


def find_corners(image: np.ndarray, pattern: tuple[int, int]) -> np.ndarray | None:
    """Inner chessboard corners ``[P, 2]`` float32 (pixels, row by row), or None when not found.

    Args:
        image: ``[H, W]`` grey or ``[H, W, 3]`` BGR uint8.
        pattern: inner corners (columns, rows).
    """
    grey = _grey(image)
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    found, corners = cv2.findChessboardCorners(grey, tuple(pattern), flags=flags)
    if not found or corners is None:
        return None
    # search window: about a third of a square, at least 2 px (tiny images), at most 11 px
    pts = corners.reshape(-1, 2)
    c = int(pattern[0])
    square_px = float(np.median(np.linalg.norm(np.diff(pts.reshape(-1, c, 2), axis=1), axis=-1)))
    win = int(np.clip(square_px / 3.0, 2, 11))
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-4)
    corners = cv2.cornerSubPix(grey, corners, (win, win), (-1, -1), criteria)
    return corners.reshape(-1, 2).astype(np.float32)


def list_images(spec) -> list[Path]:
    """A folder (its images), a glob pattern, one file, or a list of any of these -> image paths
    (sorted within each folder or glob).

    Raises:
        CalibrationError: a path that is neither a folder, a file nor a glob with matches.
    """
    if isinstance(spec, (list, tuple)):
        return [p for s in spec for p in list_images(s)]
    p = Path(spec)
    if p.is_dir():
        return sorted(q for q in p.iterdir() if q.is_file() and q.suffix.lower() in IMAGE_SUFFIXES)
    if p.is_file():
        return [p]
    if any(ch in str(spec) for ch in "*?["):
        found = sorted(Path(q) for q in glob.glob(str(spec)))
        if found:
            return found
    raise CalibrationError(f"{spec}: no such folder, file or glob match")


def list_image_pairs(left, right) -> list[tuple[Path, Path]]:
    """Pair up left and right images (folders or glob patterns), in sorted order.

    Files with the same name in both are paired when every name matches; otherwise the two
    sorted lists are paired in order, which needs equal counts.

    Raises:
        CalibrationError: no images, or unequal counts without matching names.
    """
    L, R = list_images(left), list_images(right)
    for spec, paths in ((left, L), (right, R)):
        if not paths:
            raise CalibrationError(f"{spec}: no images ({', '.join(IMAGE_SUFFIXES)})")
    by_name = {p.name: p for p in R}
    if all(p.name in by_name for p in L) and len(L) == len(R):
        return [(p, by_name[p.name]) for p in L]
    if len(L) != len(R):
        raise CalibrationError(f"{left} has {len(L)} images but {right} has {len(R)}: every pair needs both")
    return list(zip(L, R))


@dataclass
class BoardViews:
    """The board found (or not) in each image of one camera.

    Attributes:
        names: a name per image (for messages and the table).
        corners: per image, ``[P, 2]`` float32 pixels (row by row) or None where the board was
            not found or the image could not be read.
        reasons: per image, why it has no corners ('' where it has).
        image_size: (width, height) in pixels, shared by every readable image.
        paths: the image files, when the views came from files.
    """

    names: list[str]
    corners: list[np.ndarray | None]
    reasons: list[str]
    image_size: tuple[int, int]
    paths: list[Path] = field(default_factory=list)

    @property
    def found(self) -> list[int]:
        """Indices of the images where the board was found."""
        return [i for i, c in enumerate(self.corners) if c is not None]


def detect_boards(images: Sequence[np.ndarray | None], pattern: tuple[int, int],
                  names: Sequence[str] | None = None, what: str = "image") -> BoardViews:
    """Find the board in every image of one camera.

    Args:
        images: ``[H, W]`` grey or ``[H, W, 3]`` BGR uint8 images; None for an unreadable file.
        pattern: inner corners (columns, rows).
        names: a name per image (default ``image 0`` ...).
        what: how messages call the images.
    Raises:
        CalibrationError: no readable image, or images of different sizes (naming the first
            one that differs).
    """
    names = list(names) if names is not None else [f"{what} {i}" for i in range(len(images))]
    size = None
    corners, reasons = [], []
    for name, img in zip(names, images):
        if img is None:
            corners.append(None)
            reasons.append("unreadable image")
            continue
        hw = (int(img.shape[1]), int(img.shape[0]))
        if size is None:
            size = hw
        elif hw != size:
            raise CalibrationError(f"{name}: the {what} is {hw[0]}x{hw[1]}, the first one is {size[0]}x{size[1]} "
                                   "(every view of one camera must have the same size)")
        c = find_corners(img, pattern)
        corners.append(c)
        reasons.append("" if c is not None else f"board ({pattern_text(pattern)}) not found")
    if size is None:
        raise CalibrationError(f"no readable {what} among the {len(names)} given: " + ", ".join(names[:3]))
    return BoardViews(names, corners, reasons, size)


def read_views(paths: Sequence[Path], pattern: tuple[int, int]) -> BoardViews:
    """:func:`detect_boards` on image files, named by their file name (by their path where two
    names are the same); an unreadable file is a view without corners."""
    images = [cv2.imread(str(p), cv2.IMREAD_GRAYSCALE) for p in paths]
    names = [p.name for p in paths]
    views = detect_boards(images, pattern, names if len(set(names)) == len(names) else [str(p) for p in paths])
    views.paths = list(paths)
    return views
