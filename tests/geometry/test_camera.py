"""Camera model against OpenCV and float64 geometry."""

import cv2
import numpy as np
import pytest
import torch

from torchmocap.geometry import CalibrationError, StereoRig, load_calib, load_opencv_stereo, save_calib


def make_rig(dist_left, dist_right):
    R = cv2.Rodrigues(np.array([0.01, 0.03, -0.02]))[0]
    return StereoRig.create([[400, 0, 161], [0, 410, 119], [0, 0, 1]], dist_left,
                            [[395, 0, 158], [0, 400, 122], [0, 0, 1]], dist_right, R, [-110.0, 2.0, 1.0], 320, 240)


RIGS = {
    "5 coefficients": ([-0.25, 0.08, 0.001, -0.002, -0.01], [0.1, -0.02, 0.0, 0.001, 0.0]),
    "8 coefficients": ([-0.2, 0.05, 0.001, -0.002, 0.01, 0.02, -0.01, 0.005], [0.1, -0.02, 0, 0.001, 0, 0, 0, 0]),
    "4 coefficients": ([-0.1, 0.01, 0.0005, 0.0], [0.0, 0.0, 0.0, 0.0]),
}


def random_points(n=200, seed=0):
    rng = np.random.default_rng(seed)
    return torch.tensor(rng.uniform([-800, -600, 1500], [800, 600, 4000], (n, 3)))


@pytest.mark.parametrize("name", RIGS)
def test_projection_matches_cv2(name):
    rig = make_rig(*RIGS[name])
    X = random_points()
    uv = rig.project(X)
    for c, cam in enumerate(rig.cameras):
        rvec = cv2.Rodrigues(cam.R_cam_world.numpy())[0]
        ref, _ = cv2.projectPoints(X.numpy(), rvec, cam.t_cam_world_mm.numpy(), cam.K.numpy(),
                                   cam.dist.numpy()[: len(RIGS[name][c])])
        assert np.abs(ref[:, 0] - uv[:, c].numpy()).max() < 1e-3


def test_projection_float32_and_batch_dims():
    rig = make_rig(*RIGS["5 coefficients"])
    X = random_points(24).reshape(2, 3, 4, 3)
    uv64 = rig.project(X)
    uv32 = rig.to(dtype=torch.float32).project(X.float())
    assert uv64.shape == (2, 3, 4, 2, 2)
    assert (uv64 - uv32.double()).abs().max() < 1e-3


@pytest.mark.parametrize("name", RIGS)
def test_undistort_matches_cv2(name):
    rig = make_rig(*RIGS[name])
    uv = rig.project(random_points())[:, 0]
    ref = cv2.undistortPoints(uv.numpy()[:, None], rig.left.K.numpy(), rig.left.dist.numpy()[: len(RIGS[name][0])],
                              criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-14))[:, 0]
    assert np.abs(rig.left.undistort(uv).numpy() - ref).max() < 1e-7


@pytest.mark.parametrize("name", RIGS)
def test_triangulation_round_trip(name):
    rig = make_rig(*RIGS[name])
    X = random_points()
    uv = rig.project(X)
    X_hat = rig.triangulate(uv[:, 0], uv[:, 1])
    assert (X_hat - X).abs().max() < 1e-3


def test_triangulation_matches_cv2_triangulate_points():
    rig = make_rig([0.0] * 5, [0.0] * 5)
    X = random_points(50)
    uv = rig.project(X)
    P1 = rig.left.K.numpy() @ np.hstack([np.eye(3), np.zeros((3, 1))])
    P2 = rig.right.K.numpy() @ np.hstack([rig.R.numpy(), rig.T_mm.numpy()[:, None]])
    Xh = cv2.triangulatePoints(P1, P2, uv[:, 0].numpy().T, uv[:, 1].numpy().T)
    ref = (Xh[:3] / Xh[3]).T
    assert np.abs(rig.triangulate(uv[:, 0], uv[:, 1]).numpy() - ref).max() < 1e-3


def test_epipolar_distance():
    rig = make_rig(*RIGS["5 coefficients"])
    uv = rig.project(random_points())
    d_true = rig.epipolar_distance(uv[:, 0], uv[:, 1])
    assert d_true.abs().max() < 1e-6
    # moving the right point perpendicular to the (nearly horizontal) epipolar line by 3 px
    d_off = rig.epipolar_distance(uv[:, 0], uv[:, 1] + torch.tensor([0.0, 3.0], dtype=torch.float64))
    assert 2.0 < float(d_off.median()) < 4.0
    # wrong pairs are far from each other's epipolar lines
    d_wrong = rig.epipolar_distance(uv[:, 0], uv.flip(0)[:, 1])
    assert float(d_wrong.median()) > 5.0


def test_fundamental_matrix_is_the_essential_matrix_in_pixels():
    rig = make_rig(*RIGS["5 coefficients"])
    R, T = rig.R.numpy(), rig.T_mm.numpy()
    T_cross = np.stack([np.cross(T, e) for e in np.eye(3)], axis=1)  # [T]x, column j = T x e_j
    F = np.linalg.inv(rig.right.K.numpy()).T @ T_cross @ R @ np.linalg.inv(rig.left.K.numpy())
    assert np.abs(rig.fundamental_matrix().numpy() - F).max() <= 1e-12 * np.abs(F).max()


def test_calib_round_trip_and_cv2_readable(tmp_path):
    rig = make_rig(*RIGS["5 coefficients"])
    path = tmp_path / "calib.yaml"
    save_calib(rig, path)
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    assert fs.getNode("K1").mat().shape == (3, 3)
    assert int(fs.getNode("image_width").real()) == 320
    np.testing.assert_allclose(fs.getNode("T").mat().ravel(), rig.T_mm.numpy())
    fs.release()
    back = load_calib(path)
    X = random_points(20)
    assert (back.project(X) - rig.project(X)).abs().max() < 1e-9
    assert back.baseline_mm == pytest.approx(rig.baseline_mm)


def _write(path, **entries):
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    for k, v in entries.items():
        fs.write(k, v)
    fs.release()


GOOD = dict(image_width=320, image_height=240, K1=np.array([[400.0, 0, 160], [0, 400, 120], [0, 0, 1]]),
            D1=np.zeros((1, 5)), K2=np.array([[400.0, 0, 160], [0, 400, 120], [0, 0, 1]]), D2=np.zeros((1, 5)),
            R=np.eye(3), T=np.array([[-110.0], [0], [0]]))


@pytest.mark.parametrize("change, key", [
    ({"K1": None}, "K1"),
    ({"K2": np.array([[-400.0, 0, 160], [0, 400, 120], [0, 0, 1]])}, "K2"),
    ({"D1": np.array([[0.1, np.nan, 0, 0, 0]])}, "D1"),
    ({"R": np.zeros((3, 3))}, "R"),
    ({"R": np.eye(3)[:2]}, "R"),
    ({"T": np.array([[1.0, 2.0]])}, "T"),
    ({"image_width": None}, "image_width"),
])
def test_bad_calib_names_file_and_key(tmp_path, change, key):
    entries = dict(GOOD)
    for k, v in change.items():
        if v is None:
            entries.pop(k)
        else:
            entries[k] = v
    path = tmp_path / "calib.yaml"
    _write(path, **entries)
    with pytest.raises(CalibrationError) as err:
        load_calib(path)
    assert str(path) in str(err.value) and f"'{key}'" in str(err.value)


def test_missing_and_garbage_calib(tmp_path):
    with pytest.raises(CalibrationError, match="not found"):
        load_calib(tmp_path / "nope.yaml")
    bad = tmp_path / "calib.yaml"
    bad.write_text("%YAML:1.0\n---\nK1: [unclosed\n")
    with pytest.raises(CalibrationError, match="calib.yaml"):
        load_calib(bad)


def test_reads_opencv_stereo_calib_sample(tmp_path):
    rig = make_rig(*RIGS["5 coefficients"])
    _write(tmp_path / "intrinsics.yml", M1=rig.left.K.numpy(), D1=rig.left.dist.numpy()[:5][None],
           M2=rig.right.K.numpy(), D2=rig.right.dist.numpy()[:5][None])
    # the sample's T is in chessboard squares; here one square = 25 mm
    _write(tmp_path / "extrinsics.yml", R=rig.R.numpy(), T=rig.T_mm.numpy()[:, None] / 25.0,
           R1=np.eye(3), R2=np.eye(3), P1=np.zeros((3, 4)), P2=np.zeros((3, 4)), Q=np.zeros((4, 4)))
    back = load_opencv_stereo(tmp_path / "intrinsics.yml", tmp_path / "extrinsics.yml", (320, 240), T_scale_mm=25.0)
    X = random_points(20)
    assert (back.project(X) - rig.project(X)).abs().max() < 1e-6
