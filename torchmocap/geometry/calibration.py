"""Stereo calibration from chessboard image pairs (OpenCV), writing the ``calib.yaml`` contract.

Steps: find the board's inner corners in every image (:mod:`torchmocap.geometry.chessboard`);
reject pairs where either image lacks the board (and say which); take each camera's intrinsics
from a file (the two-stage workflow: ``calibrate intrinsics`` per camera first) or fit them to
every image where that camera found the board (:mod:`torchmocap.geometry.intrinsics`); fit the
pair's R, T with those intrinsics held (``cv2.stereoCalibrate``, ``CALIB_FIX_INTRINSIC``);
check that fit (below); then, when neither camera's intrinsics came from a file, refine
everything jointly. The result is a :class:`torchmocap.geometry.camera.StereoRig` with
``X_right = R X_left + T`` and T in mm (the board's square size sets the unit).

Checks of the fit with the intrinsics held:

* **zero baseline**: T shorter than :data:`ZERO_BASELINE_SQUARES` of a square means both
  cameras saw the board from the same place, i.e. the same images were given for both; an error.
* **unsynchronised pairs**: when the board moves between the left and the right exposure, no
  rigid R, T fits all pairs, so the stereo RMS grows far beyond what each camera reaches alone.
  A stereo RMS over :data:`SYNC_RATIO` times the worse camera's own RMS *and* over
  :data:`SYNC_FLOOR_PX` is an error naming the worst pairs (``force=True``: a warning, and the
  result stays the held-intrinsics fit, since a joint refinement on such pairs bends the
  intrinsics to absorb the motion).

Distortion model: OpenCV's default, k1, k2, p1, p2, k3 all free (``fix_k3=True`` holds k3 at 0).

The two cameras must see the board in the same orientation: OpenCV may number a board's
corners from either end, so for each pair the right image's corner order is reversed when its
first-to-last corner direction disagrees with the left image's.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import cv2
import numpy as np

from torchmocap.geometry.calib_io import CalibrationError
from torchmocap.geometry.camera import StereoRig
from torchmocap.geometry.chessboard import (IMAGE_SUFFIXES, BoardViews, board_points, detect_boards, find_corners,
                                            list_image_pairs, pattern_text)
from torchmocap.geometry.intrinsics import calibrate_camera, distortion_flags, error_table
from torchmocap.geometry.intrinsics_io import Intrinsics

__all__ = ["CalibrationResult", "board_points", "find_corners", "calibrate_stereo", "stereo_from_views",
           "list_image_pairs", "calibrate_from_files", "IMAGE_SUFFIXES", "SYNC_RATIO", "SYNC_FLOOR_PX",
           "ZERO_BASELINE_SQUARES"]

SYNC_RATIO = 5.0
"""Stereo RMS (intrinsics held) over this many times the worse camera's own RMS: unsynchronised."""
SYNC_FLOOR_PX = 2.0
"""... and over this many pixels (so that very sharp cameras do not trip the ratio alone)."""
ZERO_BASELINE_SQUARES = 0.01
"""A baseline under this fraction of a square is no baseline: the same images for both cameras."""


@dataclass
class CalibrationResult:
    """What :func:`calibrate_stereo` found.

    Attributes:
        rig: the calibrated :class:`~torchmocap.geometry.camera.StereoRig` (float64, T in mm).
        rms_px: RMS reprojection error (px) of the final stereo fit, over both cameras.
        rms_left_px, rms_right_px: RMS reprojection error of each camera's own calibration
            (of its intrinsics file where one was given).
        rms_held_px: RMS of the stereo fit with both cameras' intrinsics held (the checks' fit).
        used: names of the pairs used for the stereo fit.
        rejected: ``(name, reason)`` of every pair left out.
        per_pair_px: ``[n, 2]`` RMS reprojection error (px) of each used pair, left and right.
        corners: ``(left [P, 2], right [P, 2])`` pixels of each used pair (right in the left's order).
        warnings: what ``force`` let through.
        paths: ``(left, right)`` image files of each used pair, when the pairs came from files.
        refined: whether the intrinsics were refined jointly with R, T.
    """

    rig: StereoRig
    rms_px: float
    rms_left_px: float
    rms_right_px: float
    used: list[str] = field(default_factory=list)
    rejected: list[tuple[str, str]] = field(default_factory=list)
    per_pair_px: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    corners: list[tuple[np.ndarray, np.ndarray]] = field(default_factory=list)
    rms_held_px: float = float("nan")
    warnings: list[str] = field(default_factory=list)
    paths: list[tuple[Path, Path]] = field(default_factory=list)
    refined: bool = True

    @property
    def per_pair_rms_px(self) -> list[float]:
        """RMS reprojection error (px) of each used pair, over both of its images."""
        return [float(v) for v in np.sqrt(np.mean(np.square(self.per_pair_px), axis=1))]

    def report(self) -> str:
        """The per-pair error table and a few lines for people: errors, baseline, focal lengths."""
        rig = self.rig
        K1, K2 = rig.left.K.numpy(), rig.right.K.numpy()
        lines = [error_table(self.used, {"left px": self.per_pair_px[:, 0], "right px": self.per_pair_px[:, 1]})]
        lines += [f"rejected {name}: {why}" for name, why in self.rejected]
        how = "intrinsics refined jointly" if self.refined else "intrinsics held"
        lines += [f"stereo RMS reprojection error {self.rms_px:.3f} px over {len(self.used)} pairs, {how} "
                  f"(left alone {self.rms_left_px:.3f} px, right alone {self.rms_right_px:.3f} px)",
                  f"baseline {rig.baseline_mm:.2f} mm; focal lengths left {K1[0, 0]:.1f}/{K1[1, 1]:.1f} px, "
                  f"right {K2[0, 0]:.1f}/{K2[1, 1]:.1f} px; image {rig.width}x{rig.height}"]
        if self.used:
            worst = int(np.argmax(self.per_pair_rms_px))
            lines.append(f"worst pair {self.used[worst]}: {self.per_pair_rms_px[worst]:.3f} px")
        return "\n".join(lines)


def _same_orientation(left: np.ndarray, right: np.ndarray) -> np.ndarray:
    """The right corners, reversed when they run the opposite way to the left ones."""
    dl = left[-1] - left[0]
    dr = right[-1] - right[0]
    return right[::-1].copy() if float(dl @ dr) < 0 else right


def _pair_reason(left: BoardViews, right: BoardViews, i: int, pattern: tuple[int, int]) -> str:
    """Why pair i has no corners in both images."""
    unreadable = [str(v.paths[i]) if v.paths else v.names[i] for v in (left, right)
                  if v.reasons[i] == "unreadable image"]
    if unreadable:
        return f"unreadable image {', '.join(unreadable)}"
    missing = [side for side, v in (("left", left), ("right", right)) if v.corners[i] is None]
    which = "either image" if len(missing) == 2 else f"the {missing[0]} image"
    return f"board ({pattern_text(pattern)}) not found in {which}"


def _camera(views: BoardViews, given: Intrinsics | None, name: str, pattern, square_mm, fix_k3) -> Intrinsics:
    """The intrinsics of one camera: ``given`` (checked against the image size) or fitted."""
    if given is None:
        return calibrate_camera(views, pattern, square_mm, fix_k3=fix_k3).intrinsics
    if given.image_size != views.image_size:
        raise CalibrationError(f"{name} are for {given.width}x{given.height} images but the images are "
                               f"{views.image_size[0]}x{views.image_size[1]}")
    return given


def _stereo_fit(obj, img_l, img_r, K1, D1, K2, D2, size, flags, R=None, T=None):
    crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-10)
    if R is None:
        R, T = np.eye(3), np.zeros((3, 1))
    out = cv2.stereoCalibrateExtended([obj] * len(img_l), img_l, img_r, K1, D1, K2, D2, size, R, T,
                                      criteria=crit, flags=flags)
    rms, K1, D1, K2, D2, R, T = out[:7]
    return float(rms), K1, D1, K2, D2, R, T, np.asarray(out[11]).reshape(len(img_l), 2)


def _check_held_fit(rms_held: float, rms_cams: tuple[float, float], T: np.ndarray, per_pair: np.ndarray,
                    names: Sequence[str], square_mm: float, corners) -> str | None:
    """Raise on a zero baseline; return the unsynchronised-pairs diagnosis (None when in sync)."""
    baseline = float(np.linalg.norm(T))
    same = all(np.array_equal(cl, cr) for cl, cr in corners)
    if same or baseline < ZERO_BASELINE_SQUARES * square_mm:
        what = "the left and right corners are identical" if same else \
            f"under {100 * ZERO_BASELINE_SQUARES:.0f} % of a {square_mm:g} mm square"
        raise CalibrationError(f"baseline {baseline:.3g} mm ({what}): both cameras saw the board from the same "
                               "place: the same images for both cameras?")
    own = max(rms_cams)
    if rms_held <= max(SYNC_RATIO * own, SYNC_FLOOR_PX):
        return None
    pair_rms = np.sqrt(np.mean(np.square(per_pair), axis=1))
    worst = np.argsort(-pair_rms)[:3]
    return (f"stereo RMS reprojection error {rms_held:.1f} px with each camera's own intrinsics held, "
            f"{rms_held / max(own, 1e-9):.0f} x the cameras' own ({rms_cams[0]:.2f} and {rms_cams[1]:.2f} px): no "
            f"rigid rig fits these pairs, so the board moved between the left and the right shot: the pairs are "
            f"not synchronised (worst: {', '.join(f'{names[i]} {pair_rms[i]:.1f} px' for i in worst)})")


def stereo_from_views(left: BoardViews, right: BoardViews, pattern: tuple[int, int], square_mm: float,
                      fix_k3: bool = False, min_pairs: int = 3, left_intrinsics: Intrinsics | None = None,
                      right_intrinsics: Intrinsics | None = None, force: bool = False,
                      intrinsics_names: tuple[str, str] = ("the left intrinsics", "the right intrinsics"),
                      names: Sequence[str] | None = None) -> CalibrationResult:
    """Calibrate a stereo rig from the two cameras' detections (view i of each is pair i).

    Args:
        left, right: :class:`BoardViews` of equal length.
        pattern, square_mm: the board (inner corners (columns, rows); side of one square, mm).
        fix_k3: hold k3 at 0 (in fitted intrinsics and the joint refinement).
        min_pairs: fewest pairs with the board in both images.
        left_intrinsics, right_intrinsics: held intrinsics (either given: no joint refinement).
        force: keep an unsynchronised fit, with a warning in ``warnings``.
        intrinsics_names: how messages name the two intrinsics (their files).
        names: a name per pair (default: the left views' names).
    Raises:
        CalibrationError: sizes differ, too few pairs, a zero baseline, unsynchronised pairs
            (unless ``force``), intrinsics for another image size.
    """
    if len(left.names) != len(right.names):
        raise CalibrationError(f"{len(left.names)} left images but {len(right.names)} right images")
    if left.image_size != right.image_size:
        raise CalibrationError("the left images are {}x{} but the right images are {}x{}".format(
            *left.image_size, *right.image_size))
    names = list(names) if names is not None else list(left.names)
    n = len(names)
    used = [i for i in range(n) if left.corners[i] is not None and right.corners[i] is not None]
    rejected = [(names[i], _pair_reason(left, right, i, pattern)) for i in range(n) if i not in used]
    if not left.found and not right.found:
        raise CalibrationError(f"the board ({pattern_text(pattern)}) was found in none of the {n} pairs: check "
                               f"the pattern (inner corners, COLSxROWS) and the images")
    if len(used) < min_pairs:
        detail = "; ".join(f"{nm}: {w}" for nm, w in rejected) or "none rejected"
        raise CalibrationError(f"only {len(used)} of {n} pairs show the board in both images, need {min_pairs} "
                               f"({detail})")
    cams = [_camera(v, g, nm, pattern, square_mm, fix_k3) for v, g, nm in
            ((left, left_intrinsics, intrinsics_names[0]), (right, right_intrinsics, intrinsics_names[1]))]
    corners = [(left.corners[i], _same_orientation(left.corners[i], right.corners[i])) for i in used]
    obj = board_points(pattern, square_mm)
    img_l, img_r = [c[:, None] for c, _ in corners], [c[:, None] for _, c in corners]
    size = left.image_size
    used_names = [names[i] for i in used]
    fit = _stereo_fit(obj, img_l, img_r, cams[0].K, cams[0].dist, cams[1].K, cams[1].dist, size,
                      cv2.CALIB_FIX_INTRINSIC)
    rms_cams = (cams[0].rms_px, cams[1].rms_px)
    rms_held = fit[0]
    unsynced = _check_held_fit(rms_held, tuple(0.0 if np.isnan(r) else r for r in rms_cams), fit[6], fit[7],
                               used_names, square_mm, corners)
    warnings = []
    if unsynced and not force:
        raise CalibrationError(unsynced + "; take both images of a pair at the same moment "
                               "(--force keeps this calibration anyway)")
    if unsynced:
        warnings.append(unsynced + "; kept as forced, with the intrinsics held")
    refine = left_intrinsics is None and right_intrinsics is None and not unsynced
    if refine:
        flags = cv2.CALIB_USE_INTRINSIC_GUESS | distortion_flags(fix_k3)
        fit = _stereo_fit(obj, img_l, img_r, *fit[1:5], size, flags, R=fit[5], T=fit[6])
    rms, K1, D1, K2, D2, R, T, per_pair = fit
    rig = StereoRig.create(K1, np.ravel(D1), K2, np.ravel(D2), R, np.ravel(T), *size)
    paths = [(left.paths[i], right.paths[i]) for i in used] if left.paths and right.paths else []
    return CalibrationResult(rig, rms, *rms_cams, used_names, rejected, per_pair, corners, rms_held, warnings,
                             paths, refine)


def calibrate_stereo(left_images: Sequence[np.ndarray], right_images: Sequence[np.ndarray],
                     pattern: tuple[int, int], square_mm: float, names: Sequence[str] | None = None,
                     fix_k3: bool = False, min_pairs: int = 3, **options) -> CalibrationResult:
    """Calibrate a stereo rig from chessboard pairs: :func:`stereo_from_views` on images.

    Args:
        left_images, right_images: matching lists of ``[H, W]`` grey or BGR uint8 images.
        names: a name per pair for the messages (default ``pair 0`` ...).
        options: ``left_intrinsics``, ``right_intrinsics``, ``force`` of :func:`stereo_from_views`.
    """
    if len(left_images) != len(right_images):
        raise CalibrationError(f"{len(left_images)} left images but {len(right_images)} right images")
    if not left_images:
        raise CalibrationError("no image pairs given")
    names = list(names) if names is not None else [f"pair {i}" for i in range(len(left_images))]
    left = detect_boards(left_images, pattern, names, "left image")
    right = detect_boards(right_images, pattern, names, "right image")
    return stereo_from_views(left, right, pattern, square_mm, fix_k3, min_pairs, names=names, **options)


def calibrate_from_files(left, right, pattern: tuple[int, int], square_mm: float, fix_k3: bool = False,
                         **options) -> CalibrationResult:
    """:func:`stereo_from_views` on image files (paired by :func:`list_image_pairs`); a pair is
    named by its file name (``left + right`` where they differ); an unreadable image rejects
    its pair with a message naming the file. ``options`` as :func:`stereo_from_views`'s."""
    pairs = list_image_pairs(left, right)
    names = [lp.name if lp.name == rp.name else f"{lp.name} + {rp.name}" for lp, rp in pairs]
    views = []
    for side, paths in (("left", [p for p, _ in pairs]), ("right", [p for _, p in pairs])):
        images = [cv2.imread(str(p), cv2.IMREAD_GRAYSCALE) for p in paths]
        v = detect_boards(images, pattern, [str(p) for p in paths], f"{side} image")
        v.paths = paths
        views.append(v)
    return stereo_from_views(*views, pattern, square_mm, fix_k3, names=names, **options)
