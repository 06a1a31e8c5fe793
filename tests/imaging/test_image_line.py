"""The stereo image processing line (torchmocap.imaging.line)."""

import cv2
import numpy as np
import pytest
import torch

from torchmocap.imaging import ImageLine, ImageMaps, ImagingConfig
from torchmocap.imaging.line import boundary_edges, open_mask, resolve_backend, straight_edge_peak

BLUE = (30, 60, 160)  # RGB shirt colour: hue ~226 deg, S ~0.64, I ~0.33
SKIN = (220, 170, 140)  # hue ~22 deg, S ~0.21, I ~0.69
GREY = (128, 128, 128)
H, W = 48, 64
X0, Y0, X1, Y1 = 16, 12, 47, 35  # inclusive rectangle corners


def _rect_pair() -> torch.Tensor:
    """[2, 3, H, W] uint8 stereo pair: a blue rectangle (and a skin disc) on grey."""
    imgs = []
    for _ in range(2):
        im = np.full((H, W, 3), GREY, np.uint8)
        cv2.rectangle(im, (X0, Y0), (X1, Y1), BLUE, -1)
        cv2.circle(im, (6, 6), 3, SKIN, -1)
        imgs.append(im)
    return torch.from_numpy(np.stack(imgs)).permute(0, 3, 1, 2).contiguous()


def _distance_to_rect_boundary() -> np.ndarray:
    """[H, W] distance (px) from each pixel centre to the rectangle's boundary (at half pixels)."""
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    l, r, t, b = X0 - 0.5, X1 + 0.5, Y0 - 0.5, Y1 + 0.5
    dx = np.maximum(np.maximum(l - u, u - r), 0.0)
    dy = np.maximum(np.maximum(t - v, v - b), 0.0)
    outside = np.hypot(dx, dy)
    inside = np.minimum.reduce([u - l, r - u, v - t, b - v])
    return np.where((dx > 0) | (dy > 0), outside, inside)


@pytest.mark.parametrize("backend", ["kornia", "opencv"])
@pytest.mark.parametrize("spread_kernel", [3, 5])
def test_gradient_is_one_on_rectangle_boundary_and_zero_far_away(backend, spread_kernel):
    cfg = ImagingConfig(spread_kernel=spread_kernel)
    maps = ImageLine(cfg, backend=backend)(_rect_pair())
    assert isinstance(maps, ImageMaps)
    for m in (maps.gradient, maps.shirt, maps.skin):
        assert m.shape == (2, 1, H, W) and m.dtype == torch.float32
    g = maps.gradient[0, 0].numpy()
    assert g.min() >= 0.0 and g.max() <= 1.0
    # the two pixels on either side of each straight side (away from the corners) read exactly 1
    ys = np.arange(Y0 + 3, Y1 - 2)
    xs = np.arange(X0 + 3, X1 - 2)
    for col in (X0 - 1, X0, X1, X1 + 1):
        np.testing.assert_allclose(g[ys, col], 1.0, atol=1e-5)
    for row in (Y0 - 1, Y0, Y1, Y1 + 1):
        np.testing.assert_allclose(g[row, xs], 1.0, atol=1e-5)
    # one pixel further it is strictly less than 1; far away it is 0
    assert np.all(g[ys, X0 - 2] < 0.9) and np.all(g[ys, X0 + 1] < 0.9)
    d = _distance_to_rect_boundary()
    far = d > spread_kernel // 2 + 1.5
    assert far.sum() > 0.5 * H * W
    assert np.abs(g[far]).max() < 1e-6
    # masks: the shirt is the rectangle (less its 4 corner pixels, greyed by the smoothing)
    shirt = np.zeros((H, W), np.float32)
    shirt[Y0:Y1 + 1, X0:X1 + 1] = 1.0
    shirt[[Y0, Y0, Y1, Y1], [X0, X1, X0, X1]] = 0.0
    np.testing.assert_array_equal(maps.shirt[0, 0].numpy(), shirt)
    assert maps.skin[0, 0, 6, 6] == 1.0 and maps.skin[0, 0, 30, 30] == 0.0
    assert set(np.unique(maps.skin.numpy())) <= {0.0, 1.0}


def test_boundary_edges_two_pixel_wide_no_edges_on_image_border():
    f = torch.zeros(1, 1, 6, 8)
    f[..., :, :4] = 1.0  # foreground touches the left, top and bottom image borders
    e = boundary_edges(f)
    expected = torch.zeros(6, 8)
    expected[:, 3:5] = 1.0
    torch.testing.assert_close(e[0, 0], expected)


def test_straight_edge_peak_matches_blurred_line():
    for k, s in [(3, 0.8), (5, 1.0), (5, 1.5)]:
        line = np.zeros((11, 11), np.float32)
        line[:, 5:7] = 1.0
        blurred = cv2.GaussianBlur(line, (k, k), s, sigmaY=s)
        assert blurred[5, 5] == pytest.approx(straight_edge_peak(k, s), rel=1e-5)


def _cluttered_pair(seed: int) -> np.ndarray:
    """[2, H, W, 3] uint8: noisy background with blue shapes, skin discs and colour clutter."""
    rng = np.random.default_rng(seed)
    out = []
    for c in range(2):
        im = rng.integers(0, 256, size=(H, W, 3), dtype=np.uint8)
        im = cv2.GaussianBlur(im, (5, 5), 2.0)
        cv2.rectangle(im, (10 + 3 * c, 8), (40 + 3 * c, 40), BLUE, -1)
        cv2.ellipse(im, (45, 20), (10, 6), 30.0, 0, 360, (40, 90, 200), -1)
        cv2.circle(im, (20 - c, 20), 5, SKIN, -1)
        cv2.circle(im, (52, 40), 4, (170, 120, 95), -1)
        noise = rng.normal(0.0, 4.0, size=im.shape)
        out.append(np.clip(im + noise, 0, 255).astype(np.uint8))
    return np.stack(out)


def test_backends_agree():
    imgs = _cluttered_pair(1)
    cfg = ImagingConfig()
    a = ImageLine(cfg, backend="kornia")(torch.from_numpy(imgs).permute(0, 3, 1, 2))
    b = ImageLine(cfg, backend="opencv")(list(imgs))
    assert b.gradient.shape == a.gradient.shape == (2, 1, H, W)
    for name in ("shirt", "skin"):
        ma, mb = getattr(a, name), getattr(b, name)
        assert ma.sum() > 50  # the scene does contain both colours
        assert (ma != mb).float().mean() < 0.002, name
    diff = (a.gradient - b.gradient).abs()
    assert diff.mean() < 1e-3
    same = (a.shirt == b.shirt).all()
    if same:
        assert diff.max() < 1e-4
    assert 0.0 <= float(b.gradient.min()) and float(b.gradient.max()) <= 1.0


def test_float_and_uint8_inputs_agree():
    imgs = torch.from_numpy(_cluttered_pair(2)).permute(0, 3, 1, 2)
    line = ImageLine()
    a, b = line(imgs), line(imgs.float() / 255.0)
    torch.testing.assert_close(a.gradient, b.gradient)
    torch.testing.assert_close(a.skin, b.skin)


def test_config_validation():
    with pytest.raises(ValueError, match="spread_kernel"):
        ImagingConfig(spread_kernel=4)
    with pytest.raises(ValueError, match="backend"):
        ImagingConfig(backend="ivt")
    with pytest.raises(ValueError, match="skin_hsi"):
        ImagingConfig(skin_hsi=(0.0, 50.0, 0.7, 0.2, 0.0, 1.0))


@pytest.mark.parametrize("side", [3, 5])
def test_skin_opening_matches_opencv_and_removes_thin_lines(side):
    rng = np.random.default_rng(side)
    m = (rng.random((2, 40, 50)) < 0.6).astype(np.uint8)
    m[:, 5:25, 10:30] = 1  # a solid block touching ...
    m[:, 11:19, 30:50] = 0
    m[:, 14:16, 30:48] = 1  # ... a 2 px line
    m[:, 0:6, 0:8] = 1  # a block on the image border
    want = np.stack([cv2.morphologyEx(x, cv2.MORPH_OPEN, np.ones((side, side), np.uint8)) for x in m])
    got = open_mask(torch.from_numpy(m).float()[:, None], side)[:, 0].numpy()
    np.testing.assert_array_equal(got, want)
    assert (got[:, 5:25, 12:28] == 1).all() and (got[:, 14:16, 34:48] == 0).all()


def test_skin_mask_is_opened_in_both_backends():
    imgs = np.full((2, 40, 60, 3), (90, 110, 100), np.uint8)
    imgs[:, 10:30, 10:30] = (220, 170, 140)  # a skin square ...
    imgs[:, 20:22, 30:55] = (220, 170, 140)  # ... with a 2 px skin line attached
    for backend in ("kornia", "opencv"):
        skin = ImageLine(ImagingConfig(skin_opening_px=3), backend=backend)(list(imgs)).skin[:, 0]
        raw = ImageLine(ImagingConfig(skin_opening_px=1), backend=backend)(list(imgs)).skin[:, 0]
        assert raw[:, 20:22, 35:50].all() and not skin[:, 20:22, 35:50].any(), backend
        assert skin[:, 12:28, 12:28].all(), backend


def test_auto_backend_is_opencv_on_the_cpu_and_kornia_on_cuda():
    assert ImagingConfig().backend == "auto"
    assert ImageLine().backend == "opencv"  # no device: the CPU
    assert ImageLine(device="cpu").backend == ImageLine(device=torch.device("cpu")).backend == "opencv"
    assert ImageLine(device="cuda").backend == ImageLine(device=torch.device("cuda", 0)).backend == "kornia"
    assert ImageLine(ImagingConfig(backend="kornia"), device="cpu").backend == "kornia"  # explicit: kept
    assert ImageLine(ImagingConfig(backend="opencv"), device="cuda").backend == "opencv"
    assert ImageLine(device="cuda", backend="opencv").backend == "opencv"
    with pytest.raises(ValueError, match="backend"):
        resolve_backend("ivt")


def test_tracker_on_the_cpu_runs_the_opencv_line():
    from torchmocap.config import TrackConfig, replace_path
    from torchmocap.geometry import StereoRig
    from torchmocap.tracking import Tracker

    cfg = replace_path(TrackConfig(), "compute.device", "cpu")
    assert Tracker(cfg, StereoRig.paper_default(64, 48)).image_line.backend == "opencv"
    kornia = replace_path(cfg, "imaging.backend", "kornia")
    assert Tracker(kornia, StereoRig.paper_default(64, 48)).image_line.backend == "kornia"


@pytest.fixture(scope="module")
def rendered_frames(tmp_path_factory):
    """Three stereo frames of a rendered cluttered scene (textured background, skin-coloured and
    blue objects, shading), 160 x 120: [T, 2, H, W, 3] uint8 RGB."""
    from torchmocap.sources import open_sequence
    from torchmocap.synth.scene import make_scene

    path = tmp_path_factory.mktemp("line") / "wave"
    make_scene("procedural:wave", "cluttered", 0.1, 0, path, width=160, height=120, progress=None)
    seq = open_sequence(path)
    return np.stack([np.stack((f.left, f.right)) for f in seq.frames()])


def test_backends_agree_on_rendered_frames(rendered_frames):
    """The OpenCV line (the CPU default) against kornia's (the reference) on rendered frames,
    with the default colour intervals and with intervals learned from the frame (bounds right at
    the colours of the image). Tolerance: at most 0.1% of the mask pixels may differ (a pixel
    whose HSI value lies on an interval bound to float32 rounding: the two backends compute hue
    and saturation by different formulas); where the shirt masks agree the gradient maps agree
    to 1e-5 (float32 blurs in another order)."""
    from torchmocap.imaging.colors import learn_colors

    learned = learn_colors(rendered_frames[0, 0])
    for cfg in (ImagingConfig(), ImagingConfig(shirt_hsi=learned.shirt_hsi, skin_hsi=learned.skin_hsi)):
        for pair in rendered_frames:
            a = ImageLine(cfg, backend="kornia")(torch.from_numpy(pair).permute(0, 3, 1, 2))
            b = ImageLine(cfg, backend="opencv")(pair)
            for name in ("shirt", "skin"):
                ma, mb = getattr(a, name), getattr(b, name)
                assert ma.mean() > 0.005, name  # the frame does show the colour
                assert (ma != mb).float().mean() <= 0.001, name
            # the gradient at a pixel depends on the shirt mask within the spread kernel (5 x 5)
            near_diff = torch.nn.functional.max_pool2d((a.shirt != b.shirt).float(), 7, 1, 3) > 0
            diff = (a.gradient - b.gradient).abs()
            assert float(diff[~near_diff].max()) < 1e-5
            assert float(diff.mean()) < 1e-4
