"""Colour models learned from a rendered scene agree with the masks of the scene's true colours."""
import colorsys

import cv2
import numpy as np
import pytest
import yaml

from torchmocap.colors import main
from torchmocap.imaging.colors import ColorError, interval_from_samples, learn_colors
from torchmocap.config import load_config
from torchmocap.imaging import ImageLine, ImagingConfig
from torchmocap.sources import open_sequence
from torchmocap.synth.scene import make_scene


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    out = tmp_path_factory.mktemp("colors") / "seq"
    make_scene("procedural:wave", "clean", seconds=0.07, seed=0, out_dir=out, width=160, height=120)
    return out


def _masks(rgb, shirt_hsi, skin_hsi):
    maps = ImageLine(ImagingConfig(shirt_hsi=shirt_hsi, skin_hsi=skin_hsi), backend="opencv")([rgb, rgb])
    return maps.shirt[0, 0].numpy() > 0.5, maps.skin[0, 0].numpy() > 0.5


def _iou(a, b):
    return (a & b).sum() / max(1, (a | b).sum())


def _truth_masks(seq_dir, rgb):
    """Masks of the intervals made for the scene's true colours (the default intervals were
    chosen around the scenes' shirt RGB (30, 70, 200) and skin RGB (224, 172, 138))."""
    meta = yaml.safe_load((seq_dir / "meta.yaml").read_text())["scene"]
    cfg = ImagingConfig()
    for rgb_t, iv in ((meta["shirt_rgb"], cfg.shirt_hsi), (meta["skin_rgb"], cfg.skin_hsi)):
        hue = colorsys.rgb_to_hsv(*(c / 255 for c in rgb_t))[0] * 360
        assert (iv[0] <= hue <= iv[1]) if iv[0] <= iv[1] else (hue >= iv[0] or hue <= iv[1])
    return _masks(rgb, cfg.shirt_hsi, cfg.skin_hsi)


def test_automatic_colours_match_the_true_colours(scene, tmp_path, capsys):
    out, pic = tmp_path / "learned.yaml", tmp_path / "masks.png"
    base = tmp_path / "base.yaml"
    base.write_text("filter:\n  particles: 123\n")
    assert main([str(scene), "--frame", "1", "--config", str(base), "--out", str(out), "--masks", str(pic)]) == 0
    text = capsys.readouterr().out
    assert "shirt_hsi" in text and "(auto;" in text
    cfg = load_config(out)  # the full TrackConfig, rest from --config
    assert cfg.filter.particles == 123
    assert cfg.tracker.learn_colors is False  # the tracker uses these intervals, not its own
    rgb = open_sequence(scene)[1].left
    shirt, skin = _masks(rgb, cfg.imaging.shirt_hsi, cfg.imaging.skin_hsi)
    true_shirt, true_skin = _truth_masks(scene, rgb)
    assert _iou(shirt, true_shirt) > 0.9
    assert _iou(skin, true_skin) > 0.6  # the skin's blend pixels at the hands' edges differ
    assert (skin & ~true_skin).sum() < 0.3 * true_skin.sum()  # no skin found in the wall
    img = cv2.imread(str(pic))
    assert img.shape[1] == 3 * 2 * 160 + 6 and img.shape[0] > 2 * 120  # three panels, upscaled, caption


def test_box_mode(scene, capsys):
    rgb = open_sequence(scene)[0].left
    true_shirt, true_skin = _truth_masks(scene, rgb)
    ys, xs = np.nonzero(true_shirt)
    cx, cy = int(np.median(xs)), int(np.median(ys))
    # a box on the torso that also catches some wall, and one on the face
    shirt_box = (cx - 12, cy - 10, cx + 12, cy + 25)
    skin_ys, skin_xs = np.nonzero(true_skin & (np.arange(120)[:, None] < ys.min() + 3))
    fx, fy = int(np.median(skin_xs)), int(np.median(skin_ys))
    learned = learn_colors(rgb, shirt_box=shirt_box, skin_box=(fx - 4, fy - 4, fx + 5, fy + 5))
    assert learned.shirt_how == "box" and learned.skin_how == "box"
    shirt, skin = _masks(rgb, learned.shirt_hsi, learned.skin_hsi)
    assert _iou(shirt, true_shirt) > 0.9
    assert _iou(skin, true_skin) > 0.5
    assert main([str(scene), "--shirt-box", "150", "0", "170", "10"]) == 2
    assert "--shirt-box 150 0 170 10 is not a box inside the 160x120 image" in capsys.readouterr().err


def test_errors_and_intervals(tmp_path, capsys):
    grey = np.full((60, 80, 3), 128, np.uint8)
    with pytest.raises(ColorError, match="no saturated colour"):
        learn_colors(grey)
    cv2.imwrite(str(tmp_path / "grey.png"), grey)
    assert main([str(tmp_path / "grey.png")]) == 2
    assert "no saturated colour" in capsys.readouterr().err
    assert main([str(tmp_path / "nothing")]) == 2
    assert "nothing: no such sequence folder, image or video" in capsys.readouterr().err
    # a hue interval through red wraps: h_min > h_max
    samples = np.stack([np.r_[np.full(50, 355.0), np.full(50, 5.0)], np.full(100, 0.5), np.full(100, 0.5)], 1)
    h_min, h_max, s_min, s_max, i_min, i_max = interval_from_samples(samples)
    assert h_min == pytest.approx(347.0) and h_max == pytest.approx(13.0)
    assert (s_min, s_max) == (0.44, 0.56)


def test_shirt_candidates_rank_the_regions_and_learn_skin_beside_each(scene):
    """A red patch larger than the person's blue shirt pasted near the centre: the person's blue
    shirt is still a candidate (its interval contains the true hue), and so is the colours
    tool's choice; a grey image has none."""
    from torchmocap.imaging.colors import shirt_candidates

    rgb = open_sequence(scene)[0].left.copy()
    shirt_px = _truth_masks(scene, rgb)[0].sum()
    side = int(np.ceil(np.sqrt(1.5 * shirt_px)))
    rgb[5:5 + side, 8:8 + side] = (200, 40, 40)  # top-left, in the central rows
    hues = [c.shirt_hsi[:2] for c in shirt_candidates(rgb)]

    def contains(iv, hue):
        return (iv[0] <= hue <= iv[1]) if iv[0] <= iv[1] else (hue >= iv[0] or hue <= iv[1])

    blue = colorsys.rgb_to_hsv(30 / 255, 70 / 255, 200 / 255)[0] * 360
    assert any(contains(iv, blue) for iv in hues), hues  # the person's shirt is a candidate
    assert learn_colors(rgb).shirt_hsi[:2] in hues  # the colours tool's choice is among them
    with pytest.raises(ColorError):
        shirt_candidates(np.full((120, 160, 3), 128, np.uint8))  # grey: no saturated colour


def test_a_shirt_interval_ignores_the_tail_of_a_neighbouring_colour():
    """A red shirt's sample region that has grown into the bare arms (skin, 15 degrees of hue
    away) brings a 5 % tail of skin hue; the interval stays within 3.5 robust deviations (at least
    4 degrees) of the shirt's hue, plus the margin, and leaves the skin out."""
    rng = np.random.default_rng(0)
    shirt = np.column_stack((rng.normal(7.0, 0.3, 950) % 360, rng.uniform(0.3, 0.55, 950), rng.uniform(0.1, 0.5, 950)))
    arms = np.column_stack((rng.normal(22.0, 0.5, 50), rng.uniform(0.3, 0.35, 50), rng.uniform(0.3, 0.45, 50)))
    h_min, h_max = interval_from_samples(np.concatenate((shirt, arms)))[:2]
    dev = max(3.5 * 1.4826 * np.median(np.abs(shirt[:, 0] - np.median(shirt[:, 0]))), 4.0)  # its own spread, >= 4 deg
    assert h_max < 22.0 - 3 * 0.5 and h_max <= 7.0 + dev + 8.0 + 0.5
    signed_min = (h_min + 180.0) % 360.0 - 180.0  # the interval wraps through 0
    assert 7.0 - dev - 8.0 - 0.5 <= signed_min <= np.percentile(shirt[:, 0], 1.0) - 8.0 + 0.1  # covers the shirt


def test_skin_is_learned_from_bare_arms_when_no_face_is_seen():
    """Seen from behind in a short-sleeved shirt, a person's only skin is the two bare arms (long
    strips beside the shirt): the skin is learned from them (before, only compact regions, a
    face or hands, were taken)."""
    img = np.full((240, 320, 3), 170, np.uint8)
    img[90:200, 130:190] = (40, 60, 190)  # blue shirt
    img[60:90, 148:172] = (60, 45, 35)  # hair, no face
    skin = (200, 150, 120)
    img[110:185, 121:129] = skin  # bare arms beside the shirt, 1 px rim
    img[110:185, 191:199] = skin
    colours = learn_colors(img)
    lo, hi = colours.skin_hsi[0], colours.skin_hsi[1]
    hue = float(colorsys.rgb_to_hsv(*(c / 255.0 for c in skin))[0] * 360.0)
    assert (lo <= hue <= hi) if lo <= hi else (hue >= lo or hue <= hi)
