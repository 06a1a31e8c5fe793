"""Calibration files: read and write ``calib.yaml`` (OpenCV FileStorage YAML, docs/formats.md §1.1),
and read OpenCV's stereo_calib sample pair (intrinsics.yml, extrinsics.yml).

Every problem with a file raises one :class:`CalibrationError` naming the file and the key.
"""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import torch

from torchmocap.geometry.camera import StereoRig

__all__ = ["CalibrationError", "load_calib", "save_calib", "load_opencv_stereo"]


class CalibrationError(ValueError):
    """A calibration file is missing, malformed or physically impossible."""


def _open_storage(path: Path):
    if not path.is_file():
        raise CalibrationError(f"{path}: calibration file not found")
    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError) as exc:  # malformed YAML
        detail = str(exc).strip().splitlines()[-1] if str(exc).strip() else type(exc).__name__
        raise CalibrationError(f"{path}: not a readable OpenCV FileStorage file ({detail})") from None
    if not fs.isOpened():
        raise CalibrationError(f"{path}: not a readable OpenCV FileStorage file")
    return fs


def _read_matrix(fs, path: Path, key: str, shapes: tuple[tuple[int, int], ...]) -> np.ndarray:
    node = fs.getNode(key)
    if node.empty() or node.isNone():
        raise CalibrationError(f"{path}: missing key '{key}'")
    if node.isSeq():
        mat = np.asarray([node.at(i).real() for i in range(node.size())], dtype=np.float64)[None]
    else:
        mat = node.mat()
    if mat is None:
        if node.isReal() or node.isInt():
            mat = np.array([[node.real()]])
        else:
            raise CalibrationError(f"{path}: key '{key}' is not a matrix")
    mat = np.asarray(mat, dtype=np.float64)
    if mat.ndim == 1:
        mat = mat[None]
    if mat.shape not in shapes:
        want = " or ".join(f"{r}x{c}" for r, c in shapes)
        raise CalibrationError(f"{path}: key '{key}' has shape {mat.shape[0]}x{mat.shape[1]}, expected {want}")
    if not np.all(np.isfinite(mat)):
        raise CalibrationError(f"{path}: key '{key}' contains NaN or infinite values")
    return mat


def _read_int(fs, path: Path, key: str) -> int:
    node = fs.getNode(key)
    if node.empty() or node.isNone():
        raise CalibrationError(f"{path}: missing key '{key}'")
    value = node.real()
    if not math.isfinite(value) or value <= 0 or value != int(value):
        raise CalibrationError(f"{path}: key '{key}' must be a positive integer, got {value}")
    return int(value)


_DIST_SHAPES = ((1, 4), (4, 1), (1, 5), (5, 1), (1, 8), (8, 1))


def _check_intrinsics(path: Path, key: str, K: np.ndarray) -> None:
    if K[0, 0] <= 0 or K[1, 1] <= 0:
        raise CalibrationError(f"{path}: key '{key}' has a non-positive focal length "
                               f"(fx={K[0, 0]}, fy={K[1, 1]})")
    if abs(K[2, 2] - 1.0) > 1e-9 or abs(K[1, 0]) > 1e-9 or abs(K[0, 1]) > 1e-9 or np.abs(K[2, :2]).max() > 1e-9:
        raise CalibrationError(f"{path}: key '{key}' is not an intrinsic matrix [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] "
                               "(OpenCV's model has no skew)")


def _check_rotation(path: Path, key: str, R: np.ndarray) -> None:
    det = np.linalg.det(R)
    if abs(det) < 1e-6:
        raise CalibrationError(f"{path}: key '{key}' is singular (det = {det:.3g})")
    if np.abs(R @ R.T - np.eye(3)).max() > 1e-4 or det < 0:
        raise CalibrationError(f"{path}: key '{key}' is not a rotation matrix (R R^T != I or det != +1)")


def _read_camera(fs, path: Path, k_key: str, d_key: str) -> tuple[np.ndarray, np.ndarray]:
    """(K ``[3, 3]``, distortion ``[1, n]`` or ``[n, 1]``) of one camera, read in that order."""
    return _read_matrix(fs, path, k_key, ((3, 3),)), _read_matrix(fs, path, d_key, _DIST_SHAPES)


def _read_pose(fs, path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(R ``[3, 3]``, T ``[3, 1]`` or ``[1, 3]``): ``X_right = R X_left + T``, read in that order."""
    return _read_matrix(fs, path, "R", ((3, 3),)), _read_matrix(fs, path, "T", ((3, 1), (1, 3)))


def _check_stereo(intrinsics_path: Path, left: tuple[str, np.ndarray], right: tuple[str, np.ndarray],
                  extrinsics_path: Path, R: np.ndarray) -> None:
    """Both intrinsic matrices (``(key, K)``), then the rotation R."""
    _check_intrinsics(intrinsics_path, *left)
    _check_intrinsics(intrinsics_path, *right)
    _check_rotation(extrinsics_path, "R", R)


def load_calib(path, dtype: torch.dtype = torch.float64) -> StereoRig:
    """Read ``calib.yaml`` (image_width, image_height, K1, D1, K2, D2, R, T in mm).

    Raises:
        CalibrationError: naming the file and the offending key.
    """
    path = Path(path)
    fs = _open_storage(path)
    try:
        width = _read_int(fs, path, "image_width")
        height = _read_int(fs, path, "image_height")
        K1, D1 = _read_camera(fs, path, "K1", "D1")
        K2, D2 = _read_camera(fs, path, "K2", "D2")
        R, T = _read_pose(fs, path)
    finally:
        fs.release()
    _check_stereo(path, ("K1", K1), ("K2", K2), path, R)
    if np.linalg.norm(T) <= 0:
        raise CalibrationError(f"{path}: key 'T' is zero: the two cameras coincide")
    return StereoRig.create(K1, D1.ravel(), K2, D2.ravel(), R, T.ravel(), width, height, dtype=dtype)


def save_calib(rig: StereoRig, path) -> None:
    """Write ``calib.yaml`` in the format of docs/formats.md §1.1 (cv2.FileStorage YAML)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    n = lambda t: t.detach().cpu().to(torch.float64).numpy()  # noqa: E731
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", int(rig.width))
    fs.write("image_height", int(rig.height))
    fs.write("K1", n(rig.left.K))
    fs.write("D1", n(rig.left.dist)[None])
    fs.write("K2", n(rig.right.K))
    fs.write("D2", n(rig.right.dist)[None])
    fs.write("R", n(rig.R))
    fs.write("T", n(rig.T_mm)[:, None])
    fs.release()


def load_opencv_stereo(intrinsics_path, extrinsics_path, image_size: tuple[int, int] | None = None,
                       T_scale_mm: float = 1.0, dtype: torch.dtype = torch.float64) -> StereoRig:
    """Read OpenCV's stereo_calib sample pair: intrinsics.yml (M1 D1 M2 D2), extrinsics.yml (R T).

    Args:
        image_size: (width, height); the sample files do not store it. When None, it is taken
            from the left principal point as (2 cx + 1, 2 cy + 1), rounded.
        T_scale_mm: millimetres per unit of T (the sample's unit is the chessboard square size).
    """
    ipath, epath = Path(intrinsics_path), Path(extrinsics_path)
    fs = _open_storage(ipath)
    try:
        K1, D1 = _read_camera(fs, ipath, "M1", "D1")
        K2, D2 = _read_camera(fs, ipath, "M2", "D2")
    finally:
        fs.release()
    fs = _open_storage(epath)
    try:
        R, T = _read_pose(fs, epath)
    finally:
        fs.release()
    _check_stereo(ipath, ("M1", K1), ("M2", K2), epath, R)
    if image_size is None:
        image_size = (int(round(2 * K1[0, 2] + 1)), int(round(2 * K1[1, 2] + 1)))
    return StereoRig.create(K1, D1.ravel(), K2, D2.ravel(), R, T.ravel() * T_scale_mm,
                            image_size[0], image_size[1], dtype=dtype)
