"""Calibration files: read and write ``calib.yaml`` (OpenCV FileStorage YAML, docs/formats.md §1.1),
and read OpenCV's stereo_calib sample pair (intrinsics.yml, extrinsics.yml).

Every problem with a file raises one :class:`CalibrationError` naming the file and the key.
``load_calib`` also checks that the numbers describe a stereo rig that films a person
(:func:`check_plausible`): values no such rig can have (a baseline in metres, a principal point
outside the image, a field of view under 2 or over 170 degrees) are errors; values that are
unusual but possible give a warning that names the likely mistake.
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import cv2
import numpy as np
import torch

from torchmocap.geometry.camera import StereoRig

__all__ = ["CalibrationError", "check_plausible", "load_calib", "save_calib", "load_opencv_stereo"]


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


def _numbers(node, path: Path, key: str) -> list[float]:
    """The numbers of a sequence node (each element a number, else an error)."""
    items = [node.at(i) for i in range(node.size())]
    if not all(item.isReal() or item.isInt() for item in items):
        raise CalibrationError(f"{path}: key '{key}' holds a value that is not a number")
    return [item.real() for item in items]


def _get(fs, path: Path, key: str):
    """The top-level node ``key`` (cv2.FileNode); an error when missing or the file is no mapping."""
    root = fs.root()
    if not root.isMap():
        raise CalibrationError(f"{path}: expected a mapping of keys (image_width, K1, ...) at the top level")
    node = fs.getNode(key)
    if node.empty() or node.isNone():
        raise CalibrationError(f"{path}: missing key '{key}'")
    return node


def _read_matrix(fs, path: Path, key: str, shapes: tuple[tuple[int, int], ...]) -> np.ndarray:
    """A matrix node: ``!!opencv-matrix`` (rows, cols, dt, data) or a plain list of numbers.

    The values are read one by one and checked against rows x cols here: OpenCV's own
    ``FileNode.mat()`` writes past its buffer when ``data`` disagrees with rows and cols.
    """
    node = _get(fs, path, key)
    if node.isSeq():
        mat = np.asarray(_numbers(node, path, key), dtype=np.float64)[None]
    elif node.isMap():
        rows, cols, data = node.getNode("rows"), node.getNode("cols"), node.getNode("data")
        if not (rows.isInt() and cols.isInt() and data.isSeq()):
            raise CalibrationError(f"{path}: key '{key}' is not a matrix (expected rows, cols, dt and data)")
        r, c = int(rows.real()), int(cols.real())
        if r <= 0 or c <= 0 or data.size() != r * c:
            raise CalibrationError(f"{path}: key '{key}' has {data.size()} data values for rows: {r}, cols: {c}")
        mat = np.asarray(_numbers(data, path, key), dtype=np.float64).reshape(r, c)
    elif node.isReal() or node.isInt():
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
    node = _get(fs, path, key)
    if not (node.isInt() or node.isReal()):
        raise CalibrationError(f"{path}: key '{key}' must be a positive integer, not text, a list or a mapping")
    value = node.real()
    if not math.isfinite(value) or value <= 0 or value != int(value):
        raise CalibrationError(f"{path}: key '{key}' must be a positive integer, got {value}")
    if value > 65536:
        raise CalibrationError(f"{path}: key '{key}' is {value:g} px: no camera image is that large")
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


BASELINE_ERROR_MM = (5.0, 10000.0)
"""|T| outside this (mm) is an error: under 5 mm is a rig measured in metres (a 0.11 m baseline
read as 0.11 mm) or a single camera; over 10 m no two cameras see one person's body from
similar sides (a value in micrometres, or a typing mistake)."""
BASELINE_WARN_MM = (30.0, 2000.0)
"""|T| outside this (mm) but within :data:`BASELINE_ERROR_MM` warns: 5-30 mm is centimetres or a
very short baseline (depth error at 3 m over 10 times a 110 mm rig's), 2-10 m an unusually
wide rig."""
FOV_ERROR_DEG = (2.0, 170.0)
"""A horizontal field of view 2 atan(W / 2 fx) outside this is an error: under 2 degrees a
person 3 m away is cut to a 10 cm strip, over 170 degrees is beyond the pinhole model (a K
for another image size, or fx in mm instead of pixels)."""
FOV_WARN_DEG = (15.0, 130.0)
"""... outside this, a warning (telephoto or fisheye lens, or a K for another resolution)."""


def _check_principal_point(path: Path, key: str, K: np.ndarray, width: int, height: int) -> None:
    cx, cy = K[0, 2], K[1, 2]
    if not (-0.5 <= cx <= width - 0.5 and -0.5 <= cy <= height - 0.5):
        raise CalibrationError(
            f"{path}: key '{key}' puts the principal point at ({cx:g}, {cy:g}) px, outside the "
            f"{width}x{height} image: K is likely for another image size (calibrated at another "
            f"resolution: scale fx, fy, cx, cy by the size ratio), or image_width / image_height are wrong")
    if abs(cx - (width - 1) / 2) > width / 4 or abs(cy - (height - 1) / 2) > height / 4:
        warnings.warn(f"{path}: key '{key}' puts the principal point at ({cx:g}, {cy:g}) px, far from the centre "
                      f"of the {width}x{height} image: is K for another image size (cropped or resized images)?",
                      UserWarning, stacklevel=3)


def _check_focal(path: Path, key: str, K: np.ndarray, width: int) -> None:
    fx, fy = K[0, 0], K[1, 1]
    fov_deg = math.degrees(2 * math.atan(width / (2 * fx)))
    what = (f"key '{key}' has fx = {fx:g} px for an image {width} px wide: a horizontal field of view of "
            f"{fov_deg:.3g} degrees")
    if not FOV_ERROR_DEG[0] <= fov_deg <= FOV_ERROR_DEG[1]:
        raise CalibrationError(f"{path}: {what}, which no camera filming a person has: K is likely for another "
                               f"image size, or fx, fy are not in pixels")
    if not FOV_WARN_DEG[0] <= fov_deg <= FOV_WARN_DEG[1]:
        warnings.warn(f"{path}: {what} (usual: {FOV_WARN_DEG[0]:g}-{FOV_WARN_DEG[1]:g}): is K for another image "
                      f"size?", UserWarning, stacklevel=3)
    if not 0.8 <= fy / fx <= 1.25:
        warnings.warn(f"{path}: key '{key}' has fx = {fx:g} and fy = {fy:g} px: pixels that far from square suggest "
                      f"a K for images resized differently in width and height", UserWarning, stacklevel=3)


def check_plausible(path, width: int, height: int, K1: np.ndarray, K2: np.ndarray, R: np.ndarray,
                    T_mm: np.ndarray) -> None:
    """Check that a calibration (already well-formed) describes a stereo rig that films a person.

    Args:
        path: the file, for messages.
        width, height: image size (px).
        K1, K2: ``[3, 3]`` intrinsics (px).
        R: ``[3, 3]`` rotation, left camera frame -> right camera frame.
        T_mm: ``[3]`` translation (mm), ``X_right = R X_left + T``.

    Raises:
        CalibrationError: a baseline outside :data:`BASELINE_ERROR_MM` (metres: "looks like
            metres"), a principal point outside the image, a field of view outside
            :data:`FOV_ERROR_DEG`. Errors: no rig for tracking a person has these values, so the
            file is wrong, and a run would give metres of error without a word.

    Warns:
        UserWarning: a baseline outside :data:`BASELINE_WARN_MM`, a principal point more than a
        quarter of the image from its centre, a field of view outside :data:`FOV_WARN_DEG`,
        non-square pixels, optical axes over 45 degrees apart, the "right" camera to the left of
        the left one. Warnings: real rigs can have these (a wide rig, a cropped image, a
        toed-in pair), but they are more often a mistake.
    """
    path = Path(path)
    baseline = float(np.linalg.norm(T_mm))
    if baseline < BASELINE_ERROR_MM[0]:
        raise CalibrationError(
            f"{path}: key 'T' gives a baseline of {baseline:g} mm: that looks like metres (T must be in mm: a "
            f"{baseline:g} m baseline is T = {np.round(np.asarray(T_mm, float) * 1000, 3).tolist()})")
    if baseline > BASELINE_ERROR_MM[1]:
        raise CalibrationError(f"{path}: key 'T' gives a baseline of {baseline:g} mm ({baseline / 1000:g} m): no stereo "
                               f"rig filming one person has its cameras that far apart (T must be in mm)")
    if not BASELINE_WARN_MM[0] <= baseline <= BASELINE_WARN_MM[1]:
        hint = "centimetres, or a very short baseline" if baseline < BASELINE_WARN_MM[0] else "an unusually wide rig"
        warnings.warn(f"{path}: key 'T' gives a baseline of {baseline:g} mm (usual: {BASELINE_WARN_MM[0]:g}-"
                      f"{BASELINE_WARN_MM[1]:g} mm; T is in mm): {hint}?", UserWarning, stacklevel=2)
    for key, K in (("K1", K1), ("K2", K2)):
        _check_principal_point(path, key, K, width, height)
        _check_focal(path, key, K, width)
    axis_deg = math.degrees(math.acos(min(1.0, max(-1.0, float(R[2, 2])))))  # angle between the optical axes
    if axis_deg > 45.0:
        warnings.warn(f"{path}: key 'R' turns the right camera {axis_deg:.0f} degrees from the left one's viewing "
                      f"direction: both must see the person (is R inverted, or from another rig?)", UserWarning,
                      stacklevel=2)
    centre_right = -np.asarray(R, float).T @ np.asarray(T_mm, float).ravel()  # in the left camera frame
    if centre_right[0] < -0.5 * baseline:
        warnings.warn(f"{path}: key 'T' puts the right camera {-centre_right[0]:.0f} mm to the LEFT of the left camera "
                      f"(x = -R^T T = {centre_right[0]:.0f} mm): T's sign flipped, or left/ and right/ swapped?",
                      UserWarning, stacklevel=2)


def load_calib(path, dtype: torch.dtype = torch.float64) -> StereoRig:
    """Read ``calib.yaml`` (image_width, image_height, K1, D1, K2, D2, R, T in mm).

    Raises:
        CalibrationError: naming the file and the offending key, also for values no stereo rig
            filming a person has (:func:`check_plausible`, which also warns of unusual ones).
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
    check_plausible(path, width, height, K1, K2, R, T.ravel())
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
