"""Stereo calibration from chessboard image pairs -> ``calib.yaml`` (docs/formats.md §8).

    python -m torchmocap.calibration BOARDS/ --pattern 9x6 --square-mm 25 --out calib.yaml
    python scripts/calibrate_stereo.py 'shots/left_*.png' 'shots/right_*.png' --square-mm 25

Argument parsing and messages only; the work is done by :mod:`torchmocap.geometry.calibration`.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2

from torchmocap.geometry.calib_io import CalibrationError, save_calib
from torchmocap.geometry.calibration import calibrate_from_files, corners_picture, list_image_pairs

__all__ = ["build_parser", "main"]


def _pattern(text: str) -> tuple[int, int]:
    try:
        c, r = (int(v) for v in text.lower().split("x"))
        if c < 2 or r < 2:
            raise ValueError
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected inner corners as COLSxROWS, e.g. 9x6, got {text!r}") from None
    return c, r


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="python scripts/calibrate_stereo.py",
        description="Stereo calibration from chessboard image pairs -> calib.yaml (image_width, image_height, "
                    "K1, D1, K2, D2, R, T in mm; X_right = R X_left + T).")
    ap.add_argument("images", nargs="+", metavar="LEFT [RIGHT]",
                    help="a folder holding left/ and right/, or the left and right image folders or globs "
                         "(quote globs: 'shots/left_*.png')")
    ap.add_argument("--pattern", type=_pattern, default=(9, 6),
                    help="inner corners of the board, COLSxROWS (default 9x6: a board of 10 x 7 squares)")
    ap.add_argument("--square-mm", type=float, required=True, help="side of one printed square, in mm (measure it)")
    ap.add_argument("--out", default="calib.yaml", help="output calibration file (default calib.yaml)")
    ap.add_argument("--k3", action="store_true", help="also estimate the k3 distortion coefficient (wide-angle lenses)")
    ap.add_argument("--corners", default=None, metavar="PNG",
                    help="save a picture of the corners found in the first pairs (to check the detection)")
    return ap


def main(argv=None) -> int:
    """Run the calibration CLI; returns the exit status (2 on bad input, with one message)."""
    args = build_parser().parse_args(argv)
    try:
        if len(args.images) == 1:
            root = Path(args.images[0])
            if not ((root / "left").is_dir() and (root / "right").is_dir()):
                raise CalibrationError(f"{root}: expected a folder with left/ and right/ subfolders "
                                       f"(or give LEFT and RIGHT)")
            left, right = root / "left", root / "right"
        elif len(args.images) == 2:
            left, right = args.images
        else:
            raise CalibrationError(f"expected one folder or LEFT RIGHT, got {len(args.images)} paths "
                                   f"(quote glob patterns so the shell does not expand them)")
        if not args.square_mm > 0:
            raise CalibrationError(f"--square-mm must be positive, got {args.square_mm}")
        result = calibrate_from_files(left, right, args.pattern, args.square_mm, fix_k3=not args.k3)
    except CalibrationError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(result.report())
    save_calib(result.rig, args.out)
    print(f"RMS reprojection error {result.rms_px:.3f} px; wrote {args.out}")
    if args.corners:
        used = set(result.used)
        pairs = [(a, b) for a, b in list_image_pairs(left, right) if f"{a} + {b}" in used]
        imgs = [(cv2.imread(str(a)), cv2.imread(str(b))) for a, b in pairs]
        if not cv2.imwrite(str(args.corners), corners_picture(imgs, result, args.pattern)):
            print(f"error: {args.corners}: cannot write the picture", file=sys.stderr)
            return 2
        print(f"wrote {args.corners}")
    if result.rms_px > 1.0:
        print("warning: RMS above 1 px: check the square size, blurred shots and the rejected pairs", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
