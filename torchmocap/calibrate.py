"""Chessboard calibration: one camera's intrinsics, or the stereo pair -> ``calib.yaml``.

    python -m torchmocap.calibrate intrinsics shots/left --pattern 9x6 --square-mm 25 --out cam_l.yaml
    python -m torchmocap.calibrate stereo BOARDS/ --pattern 9x6 --square-mm 25 --out calib.yaml
    python -m torchmocap.calibrate stereo BOARDS/ --square-mm 25 --left-intrinsics cam_l.yaml \
        --right-intrinsics cam_r.yaml

Argument parsing and messages only; the work is done by :mod:`torchmocap.geometry.intrinsics`
and :mod:`torchmocap.geometry.calibration` (formats: docs/formats.md §1.1 and §8).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2

from torchmocap.cli_common import positive_float, run_command
from torchmocap.geometry.calib_io import CalibrationError, save_calib
from torchmocap.geometry.calibration import calibrate_from_files
from torchmocap.geometry.corner_sheet import Tile, corner_sheet
from torchmocap.geometry.intrinsics import calibrate_camera_from_files
from torchmocap.geometry.intrinsics_io import load_intrinsics, save_intrinsics

__all__ = ["build_parser", "main", "MAX_TILES", "RMS_WARNING_PX"]

MAX_TILES = 12
"""Most images on the ``--corners`` sheet (stereo: 6 pairs)."""
RMS_WARNING_PX = 1.0
"""A final RMS reprojection error above this is worth a warning."""


def pattern_type(text: str) -> tuple[int, int]:
    """argparse type: inner corners as ``COLSxROWS`` (each at least 2)."""
    try:
        c, r = (int(v) for v in text.lower().split("x"))
        if c < 2 or r < 2:
            raise ValueError
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected inner corners as COLSxROWS, e.g. 9x6, got {text!r}") from None
    return c, r


def _board_options(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("--pattern", type=pattern_type, default=(9, 6),
                    help="inner corners of the board, COLSxROWS (default 9x6: a board of 10 x 7 squares)")
    ap.add_argument("--square-mm", type=positive_float, required=True,
                    help="side of one printed square, in mm (measure it)")
    ap.add_argument("--fix-k3", action="store_true",
                    help="hold the k3 distortion coefficient at 0 (default: OpenCV's model, k3 free)")
    ap.add_argument("--corners", default=None, metavar="PNG",
                    help=f"save a contact sheet of the corners found (at most {MAX_TILES} images)")


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="python -m torchmocap.calibrate",
        description="Chessboard calibration: 'intrinsics' calibrates one camera (-> an intrinsics file), "
                    "'stereo' the pair (-> calib.yaml: image_width, image_height, K1, D1, K2, D2, R, T in mm; "
                    "X_right = R X_left + T), optionally holding intrinsics from the first step.")
    sub = ap.add_subparsers(dest="command", required=True, metavar="{intrinsics,stereo}")
    intr = sub.add_parser("intrinsics", help="one camera's intrinsics from its chessboard images",
                          description="One camera's intrinsics (camera_matrix, dist_coeffs) from chessboard images.")
    intr.add_argument("images", nargs="+", metavar="FOLDER_OR_GLOB",
                      help="a folder of images, quoted glob patterns ('shots/left_*.png') or image files")
    _board_options(intr)
    intr.add_argument("--out", default="intrinsics.yaml", help="output intrinsics file (default intrinsics.yaml)")
    intr.set_defaults(run=_intrinsics)
    st = sub.add_parser("stereo", help="the stereo pair -> calib.yaml",
                        description="Stereo calibration from chessboard pairs taken at the same moment.")
    st.add_argument("images", nargs="+", metavar="BOARDS | LEFT RIGHT",
                    help="a folder holding left/ and right/, or the left and right image folders or globs "
                         "(quote globs: 'shots/left_*.png')")
    _board_options(st)
    st.add_argument("--out", default="calib.yaml", help="output calibration file (default calib.yaml)")
    st.add_argument("--left-intrinsics", default=None, metavar="YAML",
                    help="hold the left camera's intrinsics from this file ('intrinsics' output)")
    st.add_argument("--right-intrinsics", default=None, metavar="YAML", help="the same for the right camera")
    st.add_argument("--force", action="store_true",
                    help="keep a fit whose error says the pairs are not synchronised (with a warning)")
    st.add_argument("--k3", action="store_true", help=argparse.SUPPRESS)  # old option: k3 is now free by default
    st.set_defaults(run=_stereo)
    return ap


def _write_sheet(path, tiles, pattern) -> None:
    if not cv2.imwrite(str(path), corner_sheet(tiles, pattern)):
        raise OSError(f"{path}: cannot write the picture (is it a .png in an existing folder?)")
    print(f"wrote {path}")


def _warn_rms(rms_px: float) -> None:
    if rms_px > RMS_WARNING_PX:
        print(f"warning: RMS above {RMS_WARNING_PX:g} px: check the square size, blurred shots and the rejected "
              "images", file=sys.stderr)


def _intrinsics(args) -> int:
    spec = args.images if len(args.images) > 1 else args.images[0]
    result = calibrate_camera_from_files(spec, args.pattern, args.square_mm, fix_k3=args.fix_k3)
    print(result.report())
    save_intrinsics(result.intrinsics, args.out, args.pattern, args.square_mm)
    print(f"wrote {args.out}")
    if args.corners:
        views = result.views
        errors = dict(zip(result.used, result.per_view_rms_px))
        tiles = [Tile(cv2.imread(str(p)), c, name, errors.get(name))
                 for p, c, name in list(zip(views.paths, views.corners, views.names))[:MAX_TILES]]
        _write_sheet(args.corners, tiles, args.pattern)
    _warn_rms(result.intrinsics.rms_px)
    return 0


def _stereo_folders(images: list[str]) -> tuple:
    if len(images) == 1:
        root = Path(images[0])
        if not ((root / "left").is_dir() and (root / "right").is_dir()):
            raise CalibrationError(f"{root}: expected a folder with left/ and right/ subfolders "
                                   "(or give LEFT and RIGHT)")
        return root / "left", root / "right"
    if len(images) == 2:
        return images[0], images[1]
    raise CalibrationError(f"expected one folder or LEFT RIGHT, got {len(images)} paths "
                           "(quote glob patterns so the shell does not expand them)")


def _stereo(args) -> int:
    left, right = _stereo_folders(args.images)
    held = [None if f is None else load_intrinsics(f) for f in (args.left_intrinsics, args.right_intrinsics)]
    names = (f"{args.left_intrinsics} (--left-intrinsics)", f"{args.right_intrinsics} (--right-intrinsics)")
    result = calibrate_from_files(left, right, args.pattern, args.square_mm, fix_k3=args.fix_k3,
                                  left_intrinsics=held[0], right_intrinsics=held[1], force=args.force,
                                  intrinsics_names=names)
    print(result.report())
    save_calib(result.rig, args.out)
    print(f"RMS reprojection error {result.rms_px:.3f} px; wrote {args.out}")
    if args.corners:
        tiles = []
        for (lp, rp), (cl, cr), err in list(zip(result.paths, result.corners, result.per_pair_px))[:MAX_TILES // 2]:
            tiles += [Tile(cv2.imread(str(lp)), cl, f"left {lp.name}", float(err[0])),
                      Tile(cv2.imread(str(rp)), cr, f"right {rp.name}", float(err[1]))]
        _write_sheet(args.corners, tiles, args.pattern)
    for w in result.warnings:
        print(f"warning: {w}", file=sys.stderr)
    if not result.warnings:
        _warn_rms(result.rms_px)
    return 0


def main(argv=None) -> int:
    """Run the calibration CLI; returns the exit status (2 on bad input, with one ``error:`` line)."""
    args = build_parser().parse_args(argv)
    return run_command(lambda: args.run(args))


if __name__ == "__main__":
    sys.exit(main())
