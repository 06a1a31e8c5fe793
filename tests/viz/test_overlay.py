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
