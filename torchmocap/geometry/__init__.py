"""Cameras, stereo rigs, lens distortion, triangulation, rotations and calibration I/O."""

from torchmocap.geometry.camera import CalibrationError, PinholeCamera, StereoRig, load_calib, save_calib

__all__ = ["CalibrationError", "PinholeCamera", "StereoRig", "load_calib", "save_calib"]
