"""The torso depth measurement (``cues.torso_depth``) against float64 references: an exact
disparity on an ideal rig, and a plane rendered through OpenCV's own distortion model."""

import math

import cv2
import numpy as np
import pytest
import torch

from torchmocap.blobs.shirt_depth import measure_shirt_depth, modal_ends, row_runs
from torchmocap.cues.torso_depth import log_p_torso_depth
from torchmocap.geometry.camera import StereoRig


def _pair(left: np.ndarray, right: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(np.stack([left, right]).astype(np.float32))[:, None]


def test_rectangle_shifted_by_d_pixels_measures_f_b_over_d():
    # an ideal rig (no distortion, equal cameras, 110 mm baseline): a region whose columns are
    # shifted by exactly d pixels has its contours at depth f B / d
    rig = StereoRig.paper_default()
    f, B = 390.0, 110.0
    for d in (12, 18, 25):
        left = np.zeros((240, 320))
        right = np.zeros((240, 320))
        left[60:200, 140:200] = 1
        right[60:200, 140 - d:200 - d] = 1
        m = measure_shirt_depth(_pair(left, right), rig, band_mm=400.0)
        assert m is not None
        assert m.depth_mm == pytest.approx(f * B / d, rel=1e-6)
        assert m.mm_per_px == pytest.approx((f * B / d) ** 2 / (f * B), rel=1e-6)
        # the rows' midpoints: the region's middle column, (139.5 + 199.5) / 2 = 169.5 px
        assert float(m.centre_mm[0]) == pytest.approx((169.5 - 159.5) * (f * B / d) / f, abs=1e-3)
        assert m.spread_px == pytest.approx(0.0, abs=1e-6) and m.bottom_in_view


def test_clutter_touching_the_region_leaves_the_depth_exact():
    # the region of the first test, d = 18 px, with a same-coloured patch of the wall behind
    # (disparity 8 px, ~5.4 m) touching its left side over 40 of the band's ~65 rows: those
    # rows' left ends are the patch's and triangulate 3 m off; the right ends and the clean rows'
    # left ends agree, so the depth stays f B / d and the centre the region's middle, where the
    # interquartile mean of all rows follows the patch's rows (more than half of them)
    rig = StereoRig.paper_default()
    f, B, d = 390.0, 110.0, 18
    left = np.zeros((240, 320))
    right = np.zeros((240, 320))
    left[60:200, 140:200] = 1
    right[60:200, 140 - d:200 - d] = 1
    left[150:190, 100:140] = 1
    right[150:190, 92:132] = 1
    m = measure_shirt_depth(_pair(left, right), rig, band_mm=400.0, mode_window_px=1.5)
    assert m is not None
    assert m.depth_mm == pytest.approx(f * B / d, rel=1e-6)
    assert float(m.centre_mm[0]) == pytest.approx((169.5 - 159.5) * (f * B / d) / f, abs=1e-3)
    assert m.spread_px == pytest.approx(0.0, abs=1e-6)  # only rows with both ends exact


def test_the_tracker_measures_with_the_configured_window():
    from torchmocap.config import TrackConfig, replace_path
    from torchmocap.imaging import ImageMaps
    from torchmocap.tracking import Tracker

    rig = StereoRig.paper_default(dtype=torch.float32)
    left, right = np.zeros((240, 320)), np.zeros((240, 320))
    left[60:200, 140:200] = 1
    right[60:200, 122:182] = 1
    left[150:190, 100:140] = 1  # the patch of the test above
    right[150:190, 92:132] = 1
    shirt = _pair(left, right)
    maps = ImageMaps(torch.zeros_like(shirt), shirt, torch.zeros_like(shirt))
    cfg = replace_path(replace_path(TrackConfig(), "compute.device", "cpu"), "cues.torso_band_mm", 400.0)
    default = Tracker(cfg, rig).measure_torso(maps)
    modal = Tracker(replace_path(cfg, "cues.torso_mode_window_px", 1.5), rig).measure_torso(maps)
    assert modal.depth_mm == pytest.approx(390.0 * 110.0 / 18, rel=1e-5)
    assert abs(default.depth_mm - 390.0 * 110.0 / 18) > 100.0  # the interquartile mean of all rows is not


def test_modal_ends_against_a_slow_loop():
    gen = np.random.default_rng(3)
    for trial in range(30):
        M = int(gen.integers(3, 30))
        z = np.where(gen.random((2, M)) < 0.6, gen.normal(2400, 60, (2, M)), gen.uniform(1500, 5000, (2, M)))
        if trial % 3 == 0:  # two clusters of equal size: the tie goes to the nearer (larger disparity)
            z = np.stack([np.full(M, 2400.0), np.full(M, 5000.0)])
        fb, w = 390.0 * 110.0, 1.5
        got = modal_ends(torch.from_numpy(z), fb, w)
        disp = fb / z
        best, best_lo = -1, None
        for lo in np.sort(disp.ravel()):  # every window starting at an end, the last of the largest
            n = ((disp >= lo) & (disp <= lo + w)).sum()
            if n >= best:
                best, best_lo = n, lo
        assert np.array_equal(got.numpy(), (disp >= best_lo) & (disp <= best_lo + w))
    tie = modal_ends(torch.tensor([[2400.0, 2400.0], [5000.0, 5000.0]]), 390.0 * 110.0, 1.5)
    assert tie[0].all() and not tie[1].any()


def _torso_pair(d_left_edge: int, d_right_edge: int, patch: bool, whole_band: bool = False):
    """The first test's region (columns 140-199 of rows 60-199), the right image's left edge
    shifted by ``d_left_edge`` px and its right edge by ``d_right_edge`` (a turned torso: its
    two contours at different depths); ``patch``: the wall behind (disparity 8 px) touching its
    left side over rows 150-189, or every row with ``whole_band``."""
    left, right = np.zeros((240, 320)), np.zeros((240, 320))
    left[60:200, 140:200] = 1
    right[60:200, 140 - d_left_edge:200 - d_right_edge] = 1
    if patch:
        rows = slice(60, 200) if whole_band else slice(150, 190)
        left[rows, 100:140] = 1
        right[rows, 92:132] = 1
    return _pair(left, right)


def test_turned_torso_keeps_its_centre_depth_through_clutter():
    # both contours of every clean row triangulate exactly (f B / 18 and f B / 17 on the ideal
    # rig); the centre is at their mean, with or without the patch (rows with one end on the
    # patch are left out, not half-counted)
    rig = StereoRig.paper_default()
    fb = 390.0 * 110.0
    expected = 0.5 * (fb / 18 + fb / 17)
    clean = measure_shirt_depth(_torso_pair(18, 17, False), rig, band_mm=400.0)
    cluttered = measure_shirt_depth(_torso_pair(18, 17, True), rig, band_mm=400.0, mode_window_px=1.5)
    assert clean.depth_mm == pytest.approx(expected, rel=1e-6)
    assert cluttered.depth_mm == pytest.approx(expected, rel=1e-6)


def test_clutter_along_one_whole_side_gives_the_other_sides_depth():
    # every row's left end is the wall's (8 px), every right end the torso's (18 px): as many ends
    # each, the nearer window wins and no row has both ends in it, so the depth is the right
    # contour's alone (window 0: the midpoints, halfway to the wall in disparity)
    rig = StereoRig.paper_default()
    fb = 390.0 * 110.0
    m = measure_shirt_depth(_torso_pair(18, 18, True, whole_band=True), rig, band_mm=400.0, mode_window_px=1.5)
    assert m.depth_mm == pytest.approx(fb / 18, rel=1e-6)
    plain = measure_shirt_depth(_torso_pair(18, 18, True, whole_band=True), rig, band_mm=400.0)
    assert plain.depth_mm > fb / 18 + 500.0


def _render_plane_mask(K, dist, R_cam_world, t_cam_world, z_mm, x_range_mm, y_range_mm, size=(320, 240)):
    """A fronto-parallel rectangle (left camera frame, depth z_mm) as one camera sees it: each
    pixel undistorted by OpenCV, its ray cut with the plane (float64)."""
    W, H = size
    u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    pts = np.stack([u.ravel(), v.ravel()], -1)[:, None]
    xy = cv2.undistortPoints(pts, K, dist)[:, 0]  # normalised camera coordinates
    d_cam = np.concatenate([xy, np.ones((len(xy), 1))], -1)
    R, t = np.asarray(R_cam_world), np.asarray(t_cam_world).reshape(3)
    c_world = -R.T @ t
    d_world = d_cam @ R  # R^T d
    s = (z_mm - c_world[2]) / d_world[:, 2]
    X = c_world + s[:, None] * d_world
    inside = ((X[:, 0] > x_range_mm[0]) & (X[:, 0] < x_range_mm[1])
              & (X[:, 1] > y_range_mm[0]) & (X[:, 1] < y_range_mm[1]))
    return inside.reshape(H, W).astype(np.float64)


@pytest.mark.parametrize("z_mm", [2400.0, 3500.0])
def test_distorted_rig_plane_depth_within_a_fifth_of_a_pixel(z_mm):
    # a rig with distortion, different intrinsics and a small rotation (the scenes' calib.yaml):
    # the measured depth within 0.2 px of disparity of the plane's, its centre within 5 mm (the
    # masks are binary: an upright straight contour rounds alike in every row, so the mean of
    # the rows is not much finer than that; 0.11 px at 3.5 m)
    K1 = np.array([[390.0, 0, 161.3], [0, 390.39, 118.3], [0, 0, 1]])
    K2 = np.array([[391.56, 0, 157.7], [0, 391.95, 120.7], [0, 0, 1]])
    D1 = np.array([-0.045, 0.03, 0.0006, -0.0004, 0.0])
    D2 = np.array([-0.04, 0.024, -0.0005, 0.0003, 0.0])
    R = cv2.Rodrigues(np.array([0.0043, -0.0157, 0.0026]))[0]
    T = np.array([-110.0, 0.8, -1.5])
    rig = StereoRig.create(K1, D1, K2, D2, R, T, 320, 240)
    xr, yr = (-170.0, 230.0), (-150.0, 380.0)
    left = _render_plane_mask(K1, D1, np.eye(3), np.zeros(3), z_mm, xr, yr)
    right = _render_plane_mask(K2, D2, R, T, z_mm, xr, yr)
    m = measure_shirt_depth(_pair(left, right), rig, band_mm=300.0)
    assert m is not None and m.rows >= 20
    mm_per_px = z_mm ** 2 / (390.0 * 110.0)
    assert abs(m.depth_mm - z_mm) < 0.2 * mm_per_px, (m.depth_mm, z_mm)
    assert abs(float(m.centre_mm[0]) - 30.0) < 5.0  # the rectangle's middle, x = 30 mm
    # the tracker's path: the same measurement on the rig's float64 NumPy geometry
    from torchmocap.blobs.host_rig import HostRig

    host = measure_shirt_depth(_pair(left, right), rig, band_mm=300.0, host_rig=HostRig(rig))
    assert host.rows == m.rows and abs(host.depth_mm - m.depth_mm) < 1e-6
    assert torch.allclose(host.centre_mm.double(), m.centre_mm.double(), atol=1e-4)


def test_measurement_needs_a_region_in_both_images_in_front_of_the_cameras():
    rig = StereoRig.paper_default()
    left = np.zeros((240, 320))
    left[60:200, 140:200] = 1
    assert measure_shirt_depth(_pair(left, np.zeros_like(left)), rig) is None
    swapped = np.zeros_like(left)
    swapped[60:200, 150:210] = 1  # shifted the wrong way: behind the cameras
    assert measure_shirt_depth(_pair(left, swapped), rig) is None


def test_row_runs_against_a_slow_loop():
    gen = np.random.default_rng(0)
    mask = gen.random((40, 50)) < 0.7
    rows = gen.integers(0, 40, 200)
    cols = gen.integers(0, 50, 200)
    first, last, ok = row_runs(mask, rows, cols)
    for i, (r, c) in enumerate(zip(rows, cols)):
        if not mask[r, c]:
            assert not ok[i]
            continue
        a = c
        while a > 0 and mask[r, a - 1]:
            a -= 1
        b = c
        while b < 49 and mask[r, b + 1]:
            b += 1
        assert (first[i], last[i]) == (a, b)
        assert ok[i] == (a > 0 and b < 49)


def test_log_p_torso_depth_is_the_gaussian_exponent():
    z = torch.tensor([2400.0, 2450.0, 2300.0], dtype=torch.float64)
    out = log_p_torso_depth(z, 2400.0, 50.0)
    torch.testing.assert_close(out, torch.tensor([0.0, -0.5, -2.0], dtype=torch.float64))


@pytest.mark.parametrize("c", [2.0, 4.5, 8.0])
def test_log_p_torso_depth_with_an_outlier_floor_against_the_mixture(c):
    """The Gaussian mixed with a floor of c nats: log((exp(-r^2/2) + exp(-c)) / (1 + exp(-c))),
    from the float64 formula term by term; 0 at the measurement, bounded below near -c."""
    z = torch.tensor([2400.0, 2430.0, 2500.0, 2700.0, 9000.0, -5000.0], dtype=torch.float64)
    out = log_p_torso_depth(z, 2400.0, 50.0, outlier_nats=c)
    expected = [math.log((math.exp(-0.5 * ((float(v) - 2400.0) / 50.0) ** 2) + math.exp(-c)) / (1 + math.exp(-c)))
                for v in z]
    torch.testing.assert_close(out, torch.tensor(expected, dtype=torch.float64))
    assert float(out[0]) == 0.0 and float(out.min()) >= -c - math.log1p(math.exp(-c)) - 1e-12
    plain = log_p_torso_depth(z, 2400.0, 50.0)
    assert bool((out >= plain - 1e-12).all())  # never a larger penalty than the Gaussian's
