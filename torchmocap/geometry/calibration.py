"""Stereo calibration from chessboard image pairs (OpenCV), writing the ``calib.yaml`` contract.

Steps: find the board's inner corners in every image (``cv2.findChessboardCorners`` refined by
``cv2.cornerSubPix``); reject pairs where either image lacks the board (and say which);
calibrate each camera alone (``cv2.calibrateCamera``, on every image where that camera found
the board); then the pair (``cv2.stereoCalibrate``, first with the intrinsics fixed for R, T,
then refining everything jointly). The result is a :class:`torchmocap.geometry.camera.StereoRig` with
``X_right = R X_left + T`` and T in mm (the board's square size sets the unit).

Distortion model: k1, k2, p1, p2 (k3 fixed at 0 unless asked: with a few dozen views of a
mildly distorting lens, k3 mostly fits noise).

The two cameras must see the board in the same orientation: OpenCV may number a board's
corners from either end, so for each pair the right image's corner order is reversed when its
first-to-last corner direction disagrees with the left image's.
"""

from __future__ import annotations

import glob
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import cv2
import numpy as np

from torchmocap.geometry.calib_io import CalibrationError
from torchmocap.geometry.camera import StereoRig

__all__ = ["CalibrationResult", "board_points", "find_corners", "calibrate_stereo", "list_image_pairs",
           "calibrate_from_files", "corners_picture", "IMAGE_SUFFIXES"]

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


@dataclass
class CalibrationResult:
    """What :func:`calibrate_stereo` found.

    Attributes:
        rig: the calibrated :class:`~torchmocap.geometry.camera.StereoRig` (float64, T in mm).
        rms_px: RMS reprojection error (px) of the joint stereo fit, over both cameras.
        rms_left_px, rms_right_px: RMS reprojection error of each camera's own calibration.
        used: names of the pairs used for the stereo fit.
        rejected: ``(name, reason)`` of every pair left out.
        per_pair_rms_px: RMS reprojection error (px) of each used pair in the stereo fit.
        corners: ``(left [P, 2], right [P, 2])`` pixels of each used pair (right in the left's order).
    """

    rig: StereoRig
    rms_px: float
    rms_left_px: float
    rms_right_px: float
    used: list[str] = field(default_factory=list)
    rejected: list[tuple[str, str]] = field(default_factory=list)
    per_pair_rms_px: list[float] = field(default_factory=list)
    corners: list[tuple[np.ndarray, np.ndarray]] = field(default_factory=list)

    def report(self) -> str:
        """A few lines for people: errors, baseline, focal lengths, rejected pairs."""
        rig = self.rig
        K1, K2 = rig.left.K.numpy(), rig.right.K.numpy()
        lines = [f"stereo RMS reprojection error {self.rms_px:.3f} px over {len(self.used)} pairs "
                 f"(left alone {self.rms_left_px:.3f} px, right alone {self.rms_right_px:.3f} px)",
                 f"baseline {rig.baseline_mm:.2f} mm; focal lengths left {K1[0, 0]:.1f}/{K1[1, 1]:.1f} px, "
                 f"right {K2[0, 0]:.1f}/{K2[1, 1]:.1f} px; image {rig.width}x{rig.height}"]
        for name, why in self.rejected:
            lines.append(f"rejected {name}: {why}")
        if self.per_pair_rms_px:
            worst = int(np.argmax(self.per_pair_rms_px))
            lines.append(f"worst pair {self.used[worst]}: {self.per_pair_rms_px[worst]:.3f} px")
        return "\n".join(lines)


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


def _same_orientation(left: np.ndarray, right: np.ndarray) -> np.ndarray:
    """The right corners, reversed when they run the opposite way to the left ones."""
    dl = left[-1] - left[0]
    dr = right[-1] - right[0]
    return right[::-1].copy() if float(dl @ dr) < 0 else right


def calibrate_stereo(left_images: Sequence[np.ndarray], right_images: Sequence[np.ndarray],
                     pattern: tuple[int, int], square_mm: float, names: Sequence[str] | None = None,
                     fix_k3: bool = True, min_pairs: int = 3) -> CalibrationResult:
    """Calibrate a stereo rig from chessboard pairs.

    Args:
        left_images, right_images: matching lists of ``[H, W]`` grey or BGR uint8 images.
        pattern: inner corners (columns, rows) of the board.
        square_mm: side of one square (mm): sets the unit of T.
        names: a name per pair for the messages (default ``pair 0`` ...).
        fix_k3: keep the k3 distortion coefficient at 0.
        min_pairs: fewest usable pairs; fewer raise CalibrationError.
    Raises:
        CalibrationError: sizes differ, or fewer than ``min_pairs`` pairs show the board in both
            images (the message lists why each pair was rejected).
    """
    if len(left_images) != len(right_images):
        raise CalibrationError(f"{len(left_images)} left images but {len(right_images)} right images")
    names = list(names) if names is not None else [f"pair {i}" for i in range(len(left_images))]
    if not left_images:
        raise CalibrationError("no image pairs given")
    size = None
    obj = board_points(pattern, square_mm)
    per_cam = ([], [])  # image points of each camera where it found the board
    stereo_l, stereo_r, used, rejected = [], [], [], []
    for name, li, ri in zip(names, left_images, right_images):
        shapes = {tuple(li.shape[:2]), tuple(ri.shape[:2])}
        if len(shapes) != 1:
            raise CalibrationError(f"{name}: the left image is {li.shape[1]}x{li.shape[0]} but the right one "
                                   f"is {ri.shape[1]}x{ri.shape[0]}")
        hw = shapes.pop()
        if size is None:
            size = hw
        elif hw != size:
            raise CalibrationError(f"{name}: images are {hw[1]}x{hw[0]}, the first pair's are {size[1]}x{size[0]}")
        cl, cr = find_corners(li, pattern), find_corners(ri, pattern)
        if cl is not None:
            per_cam[0].append(cl)
        if cr is not None:
            per_cam[1].append(cr)
        if cl is None or cr is None:
            which = "either image" if cl is None and cr is None else ("the left image" if cl is None else "the right image")
            rejected.append((name, f"board ({pattern[0]}x{pattern[1]} inner corners) not found in {which}"))
            continue
        stereo_l.append(cl)
        stereo_r.append(_same_orientation(cl, cr))
        used.append(name)
    if not used and not per_cam[0] and not per_cam[1]:
        raise CalibrationError(f"the board ({pattern[0]}x{pattern[1]} inner corners) was found in none of the "
                               f"{len(names)} pairs: check the pattern (inner corners, COLSxROWS) and the images")
    if len(used) < min_pairs:
        detail = "; ".join(f"{n}: {w}" for n, w in rejected) or "none rejected"
        raise CalibrationError(f"only {len(used)} of {len(names)} pairs show the board in both images, need "
                               f"{min_pairs} ({detail})")
    H, W = size
    flags = cv2.CALIB_FIX_K3 if fix_k3 else 0
    rms_cam, Ks, Ds = [], [], []
    for pts in per_cam:
        rms, K, D, _, _ = cv2.calibrateCamera([obj] * len(pts), [p[:, None] for p in pts], (W, H), None, None,
                                              flags=flags)
        rms_cam.append(float(rms))
        Ks.append(K)
        Ds.append(D)
    crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-10)
    objs = [obj] * len(used)
    img_l = [p[:, None] for p in stereo_l]
    img_r = [p[:, None] for p in stereo_r]
    _, K1, D1, K2, D2, R, T, _, _ = cv2.stereoCalibrate(objs, img_l, img_r, Ks[0], Ds[0], Ks[1], Ds[1], (W, H),
                                                         criteria=crit, flags=cv2.CALIB_FIX_INTRINSIC)
    out = cv2.stereoCalibrateExtended(objs, img_l, img_r, K1, D1, K2, D2, (W, H), R, T, criteria=crit,
                                      flags=cv2.CALIB_USE_INTRINSIC_GUESS | flags)
    rms, K1, D1, K2, D2, R, T, _, _, _, _, per_view = out[:12]
    rig = StereoRig.create(K1, D1.ravel(), K2, D2.ravel(), R, T.ravel(), W, H)
    per_pair = [float(np.sqrt(np.mean(np.square(e)))) for e in np.asarray(per_view).reshape(len(used), 2)]
    return CalibrationResult(rig, float(rms), rms_cam[0], rms_cam[1], used, rejected, per_pair,
                             list(zip(stereo_l, stereo_r)))


def _expand(spec) -> list[Path]:
    """A folder (its images), a glob pattern, or a list of files -> sorted image paths."""
    if isinstance(spec, (list, tuple)):
        return [Path(p) for p in spec]
    p = Path(spec)
    if p.is_dir():
        return sorted(q for q in p.iterdir() if q.is_file() and q.suffix.lower() in IMAGE_SUFFIXES)
    if any(ch in str(spec) for ch in "*?["):
        return sorted(Path(q) for q in glob.glob(str(spec)))
    if p.is_file():
        return [p]
    raise CalibrationError(f"{spec}: no such folder, file or glob match")


def list_image_pairs(left, right) -> list[tuple[Path, Path]]:
    """Pair up left and right images (folders or glob patterns), in sorted order.

    Files with the same name in both are paired when every name matches; otherwise the two
    sorted lists are paired in order, which needs equal counts.

    Raises:
        CalibrationError: no images, or unequal counts without matching names.
    """
    L, R = _expand(left), _expand(right)
    if not L:
        raise CalibrationError(f"{left}: no images ({', '.join(IMAGE_SUFFIXES)})")
    if not R:
        raise CalibrationError(f"{right}: no images ({', '.join(IMAGE_SUFFIXES)})")
    by_name = {p.name: p for p in R}
    if all(p.name in by_name for p in L) and len(L) == len(R):
        return [(p, by_name[p.name]) for p in L]
    if len(L) != len(R):
        raise CalibrationError(f"{left} has {len(L)} images but {right} has {len(R)}: every pair needs both")
    return list(zip(L, R))


def calibrate_from_files(left, right, pattern: tuple[int, int], square_mm: float,
                         fix_k3: bool = True) -> CalibrationResult:
    """:func:`calibrate_stereo` on image files (see :func:`list_image_pairs`); an unreadable
    image rejects its pair with a message naming the file."""
    lefts, rights, names, unreadable = [], [], [], []
    for lp, rp in list_image_pairs(left, right):
        li, ri = cv2.imread(str(lp), cv2.IMREAD_GRAYSCALE), cv2.imread(str(rp), cv2.IMREAD_GRAYSCALE)
        name = f"{lp} + {rp}"
        bad = [str(p) for p, im in ((lp, li), (rp, ri)) if im is None]
        if bad:
            unreadable.append((name, f"unreadable image {', '.join(bad)}"))
            continue
        lefts.append(li)
        rights.append(ri)
        names.append(name)
    if not lefts:
        raise CalibrationError("no readable image pairs: " + "; ".join(f"{n}: {w}" for n, w in unreadable))
    result = calibrate_stereo(lefts, rights, pattern, square_mm, names, fix_k3=fix_k3)
    result.rejected = unreadable + result.rejected
    return result


def corners_picture(images: Sequence[tuple[np.ndarray, np.ndarray]], result: CalibrationResult,
                    pattern: tuple[int, int], max_pairs: int = 3) -> np.ndarray:
    """``[h, w, 3]`` BGR uint8: the first ``max_pairs`` used pairs (left | right, one pair per row)
    with the found corners drawn (OpenCV's colours run from the first corner to the last; the
    two images of a pair must show the same order)."""
    rows = []
    for (li, ri), (cl, cr) in list(zip(images, result.corners))[:max_pairs]:
        row = []
        for img, c in ((li, cl), (ri, cr)):
            bgr = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR) if img.ndim == 2 else img.copy()
            cv2.drawChessboardCorners(bgr, tuple(pattern), c[:, None].astype(np.float32), True)
            row.append(bgr)
        rows.append(np.concatenate([row[0], np.full((row[0].shape[0], 4, 3), 255, np.uint8), row[1]], axis=1))
    return np.concatenate(rows, axis=0)
