"""Cameras, stereo rigs, lens distortion, triangulation, rotations, calibration files and
chessboard stereo calibration.

``camera``: PinholeCamera, StereoRig (projection, undistortion, triangulation, epipolar
geometry); ``calib_io``: calib.yaml I/O (docs/formats.md §1.1); ``rotations``: the rotation
helpers; chessboard calibration (OpenCV): ``chessboard`` (corners, image lists),
``intrinsics`` (one camera) with ``intrinsics_io`` (its file, docs/formats.md §8.1),
``calibration`` (the stereo pair), ``corner_sheet`` (the corners picture).
"""

from torchmocap.geometry.calib_io import CalibrationError, load_calib, load_opencv_stereo, save_calib
from torchmocap.geometry.camera import PinholeCamera, StereoRig
from torchmocap.geometry.intrinsics_io import Intrinsics, load_intrinsics, save_intrinsics

__all__ = ["CalibrationError", "PinholeCamera", "StereoRig", "load_calib", "load_opencv_stereo", "save_calib",
           "Intrinsics", "load_intrinsics", "save_intrinsics"]
