"""One camera's intrinsics file (``cam.yaml``, docs/formats.md §8.1): write and read.

An OpenCV FileStorage YAML file, as ``calib.yaml`` (§1.1) is, with the keys

    image_width, image_height   the image size (px) the intrinsics belong to
    camera_matrix               3 x 3 [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] (px)
    dist_coeffs                 1 x n, OpenCV's order k1, k2, p1, p2[, k3[, k4, k5, k6]]
    rms_px                      RMS reprojection error of the fit (px); optional
    views                       number of board views the fit used; optional
    pattern, square_mm          the board ("4x7", inner corners) and its square (mm); optional

Every problem with a file raises one :class:`CalibrationError` naming the file and the key.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from torchmocap.geometry.calib_io import (_DIST_SHAPES, CalibrationError, _check_intrinsics, _open_storage,
                                          _read_int, _read_matrix)
from torchmocap.geometry.camera import PinholeCamera

__all__ = ["Intrinsics", "save_intrinsics", "load_intrinsics"]


@dataclass(frozen=True)
class Intrinsics:
    """One camera's lens model, as OpenCV fits it.

    Attributes:
        K: ``[3, 3]`` float64 intrinsic matrix (px).
        dist: ``[n]`` float64 distortion coefficients, OpenCV's order (n = 4, 5 or 8).
        width, height: the image size (px) the model belongs to.
        rms_px: RMS reprojection error of the fit (px); NaN when unknown.
        views: number of board views of the fit (0 when unknown).
    """

    K: np.ndarray
    dist: np.ndarray
    width: int
    height: int
    rms_px: float = float("nan")
    views: int = 0

    @property
    def image_size(self) -> tuple[int, int]:
        """(width, height) in pixels."""
        return self.width, self.height

    def camera(self) -> PinholeCamera:
        """A :class:`PinholeCamera` at the world origin with these intrinsics (float64)."""
        return PinholeCamera.create(self.K, self.dist, self.width, self.height)


def save_intrinsics(intr: Intrinsics, path, pattern: tuple[int, int] | None = None,
                    square_mm: float | None = None) -> None:
    """Write ``intr`` to ``path`` (the format of the module docstring)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    if not fs.isOpened():
        raise OSError(f"{path}: cannot write the intrinsics file")
    fs.write("image_width", int(intr.width))
    fs.write("image_height", int(intr.height))
    fs.write("camera_matrix", np.asarray(intr.K, np.float64))
    fs.write("dist_coeffs", np.asarray(intr.dist, np.float64).reshape(1, -1))
    if math.isfinite(intr.rms_px):
        fs.write("rms_px", float(intr.rms_px))
    if intr.views:
        fs.write("views", int(intr.views))
    if pattern is not None:
        fs.write("pattern", f"{pattern[0]}x{pattern[1]}")
    if square_mm is not None:
        fs.write("square_mm", float(square_mm))
    fs.release()


def _optional_real(fs, key: str, default: float) -> float:
    node = fs.getNode(key)
    return default if node.empty() or node.isNone() else float(node.real())


def load_intrinsics(path) -> Intrinsics:
    """Read an intrinsics file written by :func:`save_intrinsics` (or by hand, same keys).

    Raises:
        CalibrationError: the file is missing or unreadable, a key is missing, has the wrong
            shape or is not finite, or ``camera_matrix`` is not an intrinsic matrix.
    """
    path = Path(path)
    fs = _open_storage(path)
    try:
        width = _read_int(fs, path, "image_width")
        height = _read_int(fs, path, "image_height")
        K = _read_matrix(fs, path, "camera_matrix", ((3, 3),))
        dist = _read_matrix(fs, path, "dist_coeffs", _DIST_SHAPES)
        rms = _optional_real(fs, "rms_px", float("nan"))
        views = int(_optional_real(fs, "views", 0))
    finally:
        fs.release()
    _check_intrinsics(path, "camera_matrix", K)
    return Intrinsics(K, dist.ravel(), width, height, rms, views)
