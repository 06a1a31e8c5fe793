"""The overlay's labels (torchmocap.viz.overlay.draw_label): one font on an opaque box."""
import cv2
import numpy as np
import pytest

from torchmocap.viz.overlay import FONT, draw_label


@pytest.mark.parametrize("height_px", [240, 480])
def test_label_is_the_plain_glyphs_on_an_opaque_box(height_px):
    g = np.random.default_rng(0)
    canvas = g.integers(0, 256, (height_px, 2 * height_px * 4 // 3, 3), dtype=np.uint8)  # worst background
    before = canvas.copy()
    text = "123 tracking conf 0.69"
    draw_label(canvas, text, (0, 0), (255, 255, 255), height_px)
    changed = np.any(canvas != before, axis=-1)
    ys, xs = np.nonzero(changed)
    box = canvas[: ys.max() + 1, : xs.max() + 1].astype(float)
    # every pixel of the box is a blend of black (box) and white (text): nothing of the background
    # shows through and there is no second, differently thick outline
    assert np.abs(box - box.mean(-1, keepdims=True)).max() <= 1.0
    # the light pixels are exactly OpenCV's glyphs of this text drawn alone on black (the reference)
    scale, thick = (0.38, 1) if height_px == 240 else (0.76, 2)
    (tw, th), base = cv2.getTextSize(text, FONT, scale, thick)
    pad = max(2, int(round(th * 0.3)))
    ref = np.zeros_like(canvas)
    cv2.putText(ref, text, (pad, pad + th), FONT, scale, (255, 255, 255), thick, cv2.LINE_AA)
    np.testing.assert_array_equal(canvas[: ys.max() + 1, : xs.max() + 1], ref[: ys.max() + 1, : xs.max() + 1])
    # legible size: capitals 8-10 px tall at 240 rows, twice that at 480
    light = np.nonzero((box[..., 0] > 128).any(axis=1))[0]
    assert (8 if height_px == 240 else 16) <= light.max() - light.min() + 1 <= (12 if height_px == 240 else 24)
    assert box.shape[1] < canvas.shape[1] / 2  # it stays in the corner


def test_label_keeps_inside_the_image():
    canvas = np.zeros((60, 80, 3), np.uint8)
    draw_label(canvas, "a rather long label", (50, 50), (255, 0, 255), 240, box=(40, 0, 40))
    assert canvas[50, 50].tolist() == [40, 0, 40] and canvas[-1, -1].tolist() == [40, 0, 40]


def test_edge_dots_are_the_pixels_cv2_circle_of_radius_0_sets():
    from torchmocap.viz.overlay import _dots

    g = np.random.default_rng(1)
    uv = np.concatenate([g.uniform(-5, 85, (400, 2)), [[3.5, 2.5], [4.5, 7.5], [79.5, 59.4], [np.nan, 3.0]]])
    got, want = np.zeros((60, 80, 3), np.uint8), np.zeros((60, 80, 3), np.uint8)
    _dots(got, uv, (255, 255, 0))
    for u, v in uv:  # the drawing this replaced: one OpenCV call per point (the reference)
        if np.isfinite(u) and np.isfinite(v):
            cv2.circle(want, (int(round(u)), int(round(v))), 0, (255, 255, 0), -1)
    np.testing.assert_array_equal(got, want)
    assert got.any()


@pytest.fixture(scope="module")
def posed():
    """A model, its edge sampler and rig, a pose and two views (the model drawn by the test)."""
    import torch

    from torchmocap.body import BodyModel
    from torchmocap.geometry import StereoRig

    rig = StereoRig.paper_default(160, 120)
    model = BodyModel()
    q = model.rest_pose.clone()
    q[:3] = torch.tensor([0.0, 100.0, 2500.0])  # pelvis 2.5 m in front of the cameras
    g = np.random.default_rng(0)
    views = [g.integers(0, 256, (120, 160, 3), dtype=np.uint8) for _ in range(2)]
    return model, model.edge_sampler(rig), rig, q, views


def test_write_frame_draws_on_the_encoder_thread_what_draw_overlay_draws(tmp_path, posed, monkeypatch):
    import threading

    from torchmocap.blobs import BlobObservation
    from torchmocap.viz import overlay
    from torchmocap.viz.overlay import OverlayWriter, draw_overlay

    model, sampler, rig, q, (left, right) = posed
    truth = model.keypoints(q[None])[0].numpy() + 20.0
    blobs = BlobObservation.missing()
    assert np.isfinite(q.numpy()).all()
    drawn_on = []
    render = overlay.render_overlay
    monkeypatch.setattr(overlay, "render_overlay",
                        lambda *a, **k: drawn_on.append(threading.current_thread().name) or render(*a, **k))
    want = []
    for k, qk in enumerate((q, None, q + 0.01)):
        want.append(cv2.resize(draw_overlay(left, right, model, sampler, rig, qk, blobs, f"frame {k}", truth), None,
                               fx=2, fy=2, interpolation=cv2.INTER_NEAREST))
    assert (want[0] != want[1]).any()  # the model is drawn
    drawn_on.clear()
    got = []
    ow = OverlayWriter(tmp_path / "o.mp4", 25.0, codec="mp4v", progress=False)
    ow._video._encode = got.append  # what reaches the encoder
    for k, qk in enumerate((q, None, q + 0.01)):
        ow.write_frame(left, right, model, sampler, rig, qk, blobs, f"frame {k}", truth)
    ow.close()
    assert len(got) == 3 and all((a == b).all() for a, b in zip(got, want))
    assert drawn_on == ["video:o.mp4"] * 3  # not the caller's thread


def test_a_frame_maker_of_the_wrong_size_is_an_error_naming_the_video(tmp_path):
    from torchmocap.viz.video import VideoWriter

    w = VideoWriter(tmp_path / "v.mp4", 10.0, codec="mp4v")
    w.write_later(lambda: np.zeros((8, 8, 3), np.uint8), 8, 8)
    w.write_later(lambda: np.zeros((8, 6, 3), np.uint8), 8, 8)
    with pytest.raises(RuntimeError, match=r"v\.mp4: video encoding failed: a frame maker returned \(8, 6, 3\)"):
        w.close()
