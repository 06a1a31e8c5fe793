"""Calibration files wrong in meaning: a baseline in metres, a principal point outside the image,
a focal length absurd for the image size, a matrix that is no rotation."""
import math
import warnings

import cv2
import numpy as np
import pytest

from torchmocap.geometry import CalibrationError, load_calib

W, H = 320, 240
GOOD = dict(image_width=W, image_height=H, K1=np.array([[400.0, 0, 159.5], [0, 400, 119.5], [0, 0, 1]]),
            D1=np.zeros((1, 5)), K2=np.array([[400.0, 0, 159.5], [0, 400, 119.5], [0, 0, 1]]), D2=np.zeros((1, 5)),
            R=np.eye(3), T=np.array([[-110.0], [0], [0]]))


def _calib(tmp_path, **change):
    entries = {**GOOD, **change}
    path = tmp_path / "calib.yaml"
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    for k, v in entries.items():
        fs.write(k, v)
    fs.release()
    return path


def _K(fx, cx=159.5, cy=119.5, fy=None):
    return np.array([[fx, 0, cx], [0, fx if fy is None else fy, cy], [0, 0, 1.0]])


def _load_silently(path):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        return load_calib(path)


def _yaw(deg):
    a = math.radians(deg)
    return np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])


def test_a_good_rig_loads_without_a_word(tmp_path):
    assert _load_silently(_calib(tmp_path)).baseline_mm == pytest.approx(110.0)


@pytest.mark.parametrize("size", [(160, 120), (320, 240), (640, 480)])
def test_rendered_scene_calibrations_load_without_a_word(tmp_path, size):
    """The rigs of the synthetic scenes (the paper's rig at each image size) are plausible."""
    from torchmocap.synth.scene import make_scene

    seq = make_scene("procedural:wave", "clean", 0.04, 0, tmp_path / "s", width=size[0], height=size[1])
    _load_silently(seq / "calib.yaml")


def test_baseline_in_metres_is_an_error(tmp_path):
    path = _calib(tmp_path, T=np.array([[-0.11], [0.0], [0.0]]))
    with pytest.raises(CalibrationError, match=r"calib.yaml: key 'T' gives a baseline of 0.11 mm: that looks like "
                                               r"metres .*T = \[-110.0, 0.0, 0.0\]"):
        load_calib(path)


def test_baseline_beyond_any_rig_is_an_error(tmp_path):
    with pytest.raises(CalibrationError, match=r"baseline of 12000 mm \(12 m\)"):
        load_calib(_calib(tmp_path, T=np.array([[-12000.0], [0.0], [0.0]])))


@pytest.mark.parametrize("x_mm, hint", [(-15.0, "centimetres"), (-3000.0, "unusually wide")])
def test_unusual_baselines_warn(tmp_path, x_mm, hint):
    with pytest.warns(UserWarning, match=rf"key 'T' gives a baseline of {abs(x_mm):g} mm .*{hint}"):
        rig = load_calib(_calib(tmp_path, T=np.array([[x_mm], [0.0], [0.0]])))
    assert rig.baseline_mm == pytest.approx(abs(x_mm))


def test_principal_point_outside_the_image_is_an_error(tmp_path):
    with pytest.raises(CalibrationError, match=r"key 'K2' puts the principal point at \(5000, 119.5\) px, outside "
                                               r"the 320x240 image: K is likely for another image size"):
        load_calib(_calib(tmp_path, K2=_K(400.0, cx=5000.0)))


def test_principal_point_off_centre_warns(tmp_path):
    # a calibration made at 640x480 used for 320x240 images: the principal point at the corner
    with pytest.warns(UserWarning, match=r"key 'K1' puts the principal point at \(300, 230\) px, far from the centre"):
        load_calib(_calib(tmp_path, K1=_K(800.0, cx=300.0, cy=230.0)))


def _fov_deg(fx):
    """OpenCV's horizontal field of view of K (the independent reference)."""
    fovx, _, _, _, _ = cv2.calibrationMatrixValues(_K(fx), (W, H), 1.0, 1.0)
    return fovx


@pytest.mark.parametrize("fx", [3.0, 20000.0])
def test_focal_length_absurd_for_the_image_is_an_error(tmp_path, fx):
    fov = _fov_deg(fx)
    assert fov > 170 or fov < 2
    with pytest.raises(CalibrationError, match=rf"key 'K1' has fx = {fx:g} px for an image 320 px wide: a horizontal "
                                               rf"field of view of {fov:.3g} degrees"):
        load_calib(_calib(tmp_path, K1=_K(fx)))


def test_focal_length_warning_threshold_matches_opencvs_field_of_view(tmp_path):
    # fx for fields of view just inside and just outside the 15 degree warning bound (OpenCV's fovx)
    inside, outside = (W / (2 * math.tan(math.radians(d / 2))) for d in (15.5, 14.5))
    assert _fov_deg(inside) == pytest.approx(15.5) and _fov_deg(outside) == pytest.approx(14.5)
    _load_silently(_calib(tmp_path, K1=_K(inside), K2=_K(inside)))
    with pytest.warns(UserWarning, match=r"field of view of 14.5 degrees"):
        load_calib(_calib(tmp_path, K1=_K(outside), K2=_K(inside)))


def test_non_square_pixels_warn(tmp_path):
    with pytest.warns(UserWarning, match=r"fx = 400 and fy = 200 px"):
        load_calib(_calib(tmp_path, K2=_K(400.0, fy=200.0)))


@pytest.mark.parametrize("R", [1.1 * np.eye(3), np.diag([1.0, 1.0, -1.0]), np.rot90(np.eye(3))],
                         ids=["scaled", "reflection", "permutation with det -1"])
def test_a_matrix_that_is_no_rotation_is_an_error(tmp_path, R):
    with pytest.raises(CalibrationError, match=r"key 'R' is not a rotation matrix"):
        load_calib(_calib(tmp_path, R=np.ascontiguousarray(R)))


def test_cameras_looking_apart_warn(tmp_path):
    with pytest.warns(UserWarning, match=r"key 'R' turns the right camera 60 degrees"):
        load_calib(_calib(tmp_path, R=_yaw(60.0)))
    _load_silently(_calib(tmp_path, R=_yaw(10.0)))  # a toed-in pair


def test_right_camera_on_the_left_warns(tmp_path):
    with pytest.warns(UserWarning, match=r"puts the right camera 110 mm to the LEFT"):
        load_calib(_calib(tmp_path, T=np.array([[110.0], [0.0], [0.0]])))
