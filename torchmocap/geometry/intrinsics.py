"""One camera's calibration from chessboard views (``cv2.calibrateCamera``).

Distortion model: OpenCV's default, k1, k2, p1, p2, k3 all free (``fix_k3=True`` holds k3 at 0,
for a few views of a mildly distorting lens where k3 mostly fits noise). The views where the
board was not found are left out, each with its reason.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import cv2
import numpy as np

from torchmocap.geometry.calib_io import CalibrationError
from torchmocap.geometry.chessboard import BoardViews, board_points, list_images, pattern_text, read_views
from torchmocap.geometry.intrinsics_io import Intrinsics

__all__ = ["IntrinsicsResult", "calibrate_camera", "calibrate_camera_from_files", "error_table", "distortion_flags",
           "MIN_VIEWS"]

MIN_VIEWS = 3
"""Fewest views with the board that a fit accepts (OpenCV needs 3 for a stable K)."""


def error_table(names: Sequence[str], columns: dict[str, Sequence[float]]) -> str:
    """A plain-text table: one row per view, its name, then one column of px errors per key."""
    width = max([len("view")] + [len(n) for n in names])
    head = "view".ljust(width) + "".join(f"  {k:>9}" for k in columns)
    rows = [n.ljust(width) + "".join(f"  {columns[k][i]:9.3f}" for k in columns) for i, n in enumerate(names)]
    return "\n".join([head] + rows)


@dataclass
class IntrinsicsResult:
    """What :func:`calibrate_camera` found.

    Attributes:
        intrinsics: the fitted :class:`Intrinsics` (rms_px: over every used view).
        used: names of the views used.
        per_view_rms_px: RMS reprojection error (px) of each used view.
        rejected: ``(name, reason)`` of every view left out.
        views: the detections the fit came from.
    """

    intrinsics: Intrinsics
    used: list[str]
    per_view_rms_px: list[float]
    rejected: list[tuple[str, str]] = field(default_factory=list)
    views: BoardViews | None = None

    def report(self) -> str:
        """The per-view error table, rejected views, and a summary line."""
        K = self.intrinsics.K
        lines = [error_table(self.used, {"rms px": self.per_view_rms_px})]
        lines += [f"rejected {n}: {why}" for n, why in self.rejected]
        lines.append(f"RMS reprojection error {self.intrinsics.rms_px:.3f} px over {len(self.used)} views; "
                     f"fx {K[0, 0]:.2f} fy {K[1, 1]:.2f} cx {K[0, 2]:.2f} cy {K[1, 2]:.2f} px; "
                     f"dist {' '.join(f'{d:.4g}' for d in self.intrinsics.dist)}; "
                     f"image {self.intrinsics.width}x{self.intrinsics.height}")
        return "\n".join(lines)


def distortion_flags(fix_k3: bool) -> int:
    """OpenCV calibration flags of the distortion model (0: OpenCV's default, k3 free)."""
    return cv2.CALIB_FIX_K3 if fix_k3 else 0


def calibrate_camera(views: BoardViews, pattern: tuple[int, int], square_mm: float, fix_k3: bool = False,
                     min_views: int = MIN_VIEWS) -> IntrinsicsResult:
    """Fit one camera's intrinsics to the views where the board was found.

    Args:
        views: the detections (:func:`torchmocap.geometry.chessboard.detect_boards`).
        pattern: inner corners (columns, rows).
        square_mm: side of one square (mm); it does not change K, only the board poses.
        fix_k3: hold k3 at 0.
        min_views: fewest views with the board.
    Raises:
        CalibrationError: fewer than ``min_views`` views show the board (the message lists why
            each view was rejected; none found at all points at the pattern).
    """
    used = views.found
    rejected = [(views.names[i], views.reasons[i]) for i in range(len(views.names)) if views.corners[i] is None]
    if not used:
        raise CalibrationError(f"the board ({pattern_text(pattern)}) was found in none of the {len(views.names)} "
                               f"images: check the pattern (inner corners, COLSxROWS) and the images")
    if len(used) < min_views:
        detail = "; ".join(f"{n}: {w}" for n, w in rejected)
        raise CalibrationError(f"only {len(used)} of {len(views.names)} images show the board, need {min_views} "
                               f"({detail})")
    obj = board_points(pattern, square_mm)
    img = [views.corners[i][:, None] for i in used]
    out = cv2.calibrateCameraExtended([obj] * len(used), img, views.image_size, None, None,
                                      flags=distortion_flags(fix_k3))
    rms, K, D, per_view = out[0], out[1], out[2], out[-1]
    intr = Intrinsics(np.asarray(K, np.float64), np.asarray(D, np.float64).ravel(), *views.image_size,
                      float(rms), len(used))
    return IntrinsicsResult(intr, [views.names[i] for i in used], [float(e) for e in np.ravel(per_view)],
                            rejected, views)


def calibrate_camera_from_files(spec, pattern: tuple[int, int], square_mm: float,
                                fix_k3: bool = False) -> IntrinsicsResult:
    """:func:`calibrate_camera` on image files: a folder, a glob, or a list of files
    (:func:`torchmocap.geometry.chessboard.list_images`); an unreadable image is a rejected view."""
    paths = list_images(spec)
    if not paths:
        raise CalibrationError(f"{spec}: no images")
    return calibrate_camera(read_views(paths, pattern), pattern, square_mm, fix_k3=fix_k3)
