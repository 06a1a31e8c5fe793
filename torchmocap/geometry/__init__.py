"""Cameras, stereo rigs, lens distortion, triangulation, rotations, calibration files and
chessboard stereo calibration.

``camera``: PinholeCamera, StereoRig (projection, undistortion, triangulation, epipolar
geometry); ``calib_io``: calib.yaml I/O (docs/formats.md §1.1); ``rotations``: the rotation
helpers; ``calibration``: chessboard stereo calibration (OpenCV).
"""

from torchmocap.geometry.calib_io import CalibrationError, load_calib, load_opencv_stereo, save_calib
from torchmocap.geometry.camera import PinholeCamera, StereoRig

__all__ = ["CalibrationError", "PinholeCamera", "StereoRig", "load_calib", "load_opencv_stereo", "save_calib"]
