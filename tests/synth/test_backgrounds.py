"""Scene backgrounds: the ``dense`` level's clutter, photograph walls, and the old levels unchanged.

Measured on rendered frames (160 x 120) with OpenCV's HSV conversion, and for photograph walls
against the source photo mapped onto the image independently (OpenCV's undistortion of the
pixel grid, the wall plane, the tile formula, OpenCV's resize and remap).
"""
import cv2
import numpy as np
import pytest

from torchmocap.synth import dense_clutter
from torchmocap.synth.photo_textures import load_photo
from torchmocap.synth.scene_build import build_scene, load_scene_motion
from torchmocap.synth.scene_config import SCENE_LEVELS, SceneConfig
from torchmocap.synth.textures import floor_texture, wall_texture

W, H = 160, 120


def _scene(level, **kw):
    cfg = SceneConfig.for_level(level, width=W, height=H, seconds=0.2, **kw)
    return build_scene(cfg, load_scene_motion("procedural:wave", cfg))


def _frame(scene, i=0):
    """(left RGB uint8 [H, W, 3], left part map [H, W]: -1 wall / floor, else a body or object part)."""
    left, _ = scene.render_frame(i)
    res = scene.renderer.render(scene.primitives(i), scene.T_cam_world(i / scene.cfg.fps), scene.lighting(i / scene.cfg.fps))
    return left, res.part[0]


def _hue_sat(rgb):
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV).astype(np.float64)  # H 0..180, S 0..255
    return hsv[..., 0] * 2.0, hsv[..., 1] / 255.0


def _hue_dist_deg(a, b):
    return np.abs((np.asarray(a) - b + 180.0) % 360.0 - 180.0)


def test_dense_is_a_level():
    assert "dense" in SCENE_LEVELS
    cfg = SceneConfig.for_level("dense")
    assert cfg.clutter and cfg.background == "dense" and cfg.skin_distractors > 0 and cfg.shirt_distractors > 0
    assert cfg.noise_sigma > 0 and cfg.jpeg_quality == 0 and cfg.rig_motion_mm == 0  # documented choice


@pytest.mark.parametrize("seed", [0, 3])
def test_dense_background_is_saturated_clutter_of_all_hues(seed):
    """The level's definition: about 66 % of the colours (plus the 14 % shirt shades) have HSV
    saturation >= 0.5, drawn over the whole circle, so well over half of the visible wall and
    floor is saturated (> 0.4 after shading and noise) and every hue sextant holds a share; the
    procedural room of ``cluttered`` (muted, shirt hue avoided) does not."""
    fractions = {}
    for level in ("dense", "cluttered"):
        left, part = _frame(_scene(level, seed=seed))
        bg = part == -1
        hue, sat = _hue_sat(left)
        saturated = bg & (sat > 0.4)
        fractions[level] = saturated.sum() / bg.sum()
        if level == "dense":
            share = np.bincount((hue[saturated] // 60).astype(int), minlength=6)[:6] / saturated.sum()
            assert share.min() > 0.03, share
    assert fractions["dense"] > 0.5 and fractions["cluttered"] < 0.35, fractions


def test_dense_has_shirt_hue_clutter_beside_the_person():
    """Background pixels within 10 px of the body (at 160 x 120) include shirt-hue colours (within
    15 deg of the shirt's hue, saturation > 0.4): the near-subject patches and shirt shades.
    The procedural room keeps away from the shirt's hue."""
    near = {}
    for level in ("dense", "cluttered"):
        scene = _scene(level, seed=1)
        left, part = _frame(scene)
        bg = part == -1
        band = (cv2.dilate((part >= 0).astype(np.uint8), np.ones((21, 21), np.uint8)) > 0) & bg
        hue, sat = _hue_sat(left)
        shirt_hue = _hue_sat(np.uint8([[scene.cfg.shirt_rgb]]))[0][0, 0]
        near[level] = (band & (_hue_dist_deg(hue, shirt_hue) < 15.0) & (sat > 0.4)).sum() / band.sum()
    assert near["dense"] > 0.04 and near["cluttered"] < 0.01, near


def test_dense_distractors_are_shades_near_the_shirt_and_skin_hues():
    scene = _scene("dense", seed=2)
    cfg = scene.cfg
    assert len(scene.distractors) == cfg.skin_distractors + cfg.shirt_distractors
    hues = {}
    for name in ("shirt_rgb", "skin_rgb"):
        hues[name] = _hue_sat(np.uint8([[getattr(cfg, name)]]))[0][0, 0]
    d_hue = [_hue_sat(np.uint8([[d.rgb]]))[0][0, 0] for d in scene.distractors]
    want = [hues["skin_rgb"]] * cfg.skin_distractors + [hues["shirt_rgb"]] * cfg.shirt_distractors
    dist = _hue_dist_deg(d_hue, np.array(want))
    assert dist.max() <= cfg.distractor_hue_jitter_deg + 4.0 and dist.max() > 1.0, dist  # 4: uint8 rounding
    assert any(np.any(d.amplitude_mm != 0) for d in scene.distractors)  # some move


def test_photo_wall_shows_the_photograph_at_its_printed_size():
    """Each wall pixel of the left image is the photo at that pixel's wall point: OpenCV
    undistorts the pixel grid, the ray meets the wall plane, the tile formula gives the photo
    position; the photo is first shrunk by OpenCV to the image's pixel size on the wall."""
    scene = _scene("cluttered", background="photo", wall_photo="coffee", noise_sigma=0.0, floor=False, seed=5)
    left, part = _frame(scene)
    info = scene.layout["wall_photo"]
    assert info["photo"] == "coffee" and "floor_photo" in scene.layout
    bd = scene.renderer.backdrop
    K, dist = scene.rig.left.K.double().numpy(), scene.rig.left.dist.double().numpy()
    vv, uu = np.mgrid[0:H, 0:W].astype(np.float64)
    pix = np.stack((uu, vv), -1).reshape(-1, 1, 2)
    xy = cv2.undistortPoints(pix, K, dist).reshape(-1, 2)
    for _ in range(5):  # polish OpenCV's 5 iterations by reprojecting with OpenCV
        proj, _ = cv2.projectPoints(np.column_stack((xy, np.ones(len(xy)))), np.zeros(3), np.zeros(3), K, dist)
        xy = xy + (pix.reshape(-1, 2) - proj.reshape(-1, 2)) / np.diag(K)[:2]
    assert np.abs(proj.reshape(-1, 2) - pix.reshape(-1, 2)).max() < 1e-3
    xy = xy.reshape(H, W, 2)
    wall_x, wall_y = xy[..., 0] * bd.wall_z_mm, xy[..., 1] * bd.wall_z_mm  # left camera at rest = world

    def reference(photo, tile_w, offset):
        h, w = photo.shape[:2]
        tile = np.array([tile_w, tile_w * h / w])
        mm_per_px = bd.wall_z_mm / K[0, 0]
        scale = (tile_w / w) / mm_per_px  # image pixels per photo pixel
        small = cv2.resize(photo, (max(2, int(round(w * scale))), max(2, int(round(h * scale)))), interpolation=cv2.INTER_AREA)
        px = np.mod(wall_x - bd.wall_origin_mm[0] + offset[0], tile[0]) / tile[0] * small.shape[1] - 0.5
        py = np.mod(wall_y - bd.wall_origin_mm[1] + offset[1], tile[1]) / tile[1] * small.shape[0] - 0.5
        return cv2.remap(small, px.astype(np.float32), py.astype(np.float32), cv2.INTER_LINEAR,
                         borderMode=cv2.BORDER_WRAP).astype(np.float64)

    wall = cv2.erode((part == -1).astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
    assert wall.sum() > 0.5 * W * H

    def corr(ref):
        a, b = ref[wall].ravel(), left.astype(np.float64)[wall].ravel()
        return np.corrcoef(a, b)[0, 1]

    right = corr(reference(load_photo("coffee"), info["tile_width_mm"], info["offset_mm"]))
    shifted = corr(reference(load_photo("coffee"), info["tile_width_mm"], np.add(info["offset_mm"], 300.0)))
    other = corr(reference(load_photo("chelsea"), info["tile_width_mm"], info["offset_mm"]))
    assert right > 0.9 and shifted < 0.6 and other < 0.6, (right, shifted, other)


def test_mixed_hangs_photographs_among_dense_clutter():
    scene = _scene("cluttered", background="mixed", seed=2)
    posters = scene.layout["wall_photos"]
    area = sum(p["size_mm"][0] * p["size_mm"][1] for p in posters)
    ext = scene.layout["wall_extent_mm"]
    assert area > 0.3 * ext[0] * ext[1] and len({p["photo"] for p in posters}) >= 2


def test_old_levels_keep_their_room_textures_and_colours():
    """clean, cluttered and hard at the new fields' defaults: the wall and floor are the
    procedural room drawn by textures.py from the layout generator (seed, 1) first, as before
    backgrounds existed, the distractors keep the shirt and skin colours (each channel scaled
    by 0.92..1.05), and the layout
    gains no keys; a new field away from its default changes the frame."""
    for level in ("clean", "cluttered", "hard"):
        scene = _scene(level, seed=4)
        cfg, bd = scene.cfg, scene.renderer.backdrop
        assert set(scene.layout) == {"wall_z_mm", "floor_y_mm", "wall_extent_mm", "wall_mm_per_texel",
                                     "floor_mm_per_texel", "legs"}
        if not cfg.clutter:
            assert bd.wall_texture is None and bd.floor_texture is None
            continue
        rng = np.random.default_rng(np.random.SeedSequence([cfg.seed, 1]))
        ext = scene.layout["wall_extent_mm"]
        wall = wall_texture(rng, ext, bd.wall_mm_per_texel, cfg.shirt_rgb, cfg.skin_rgb, True, cfg.wall_distractor_patches)
        floor = floor_texture(rng, (ext[0], bd.wall_z_mm + 100.0), bd.floor_mm_per_texel, True)
        assert np.array_equal(wall, bd.wall_texture) and np.array_equal(floor, bd.floor_texture)
        for d in scene.distractors:
            ref = cfg.skin_rgb if d.kind in ("ball", "lamp") else cfg.shirt_rgb
            ratio = np.asarray(d.rgb, float) / np.asarray(ref, float)  # each channel x 0.92..1.05, truncated
            assert np.all(ratio >= 0.92 - 1.0 / np.asarray(ref)) and np.all(ratio <= 1.05), (d.rgb, ref)
    base, _ = _scene("cluttered", seed=4).render_frame(0)
    patched, _ = _scene("cluttered", seed=4, near_subject_patches=2).render_frame(0)
    assert not np.array_equal(base, patched)


def test_unknown_background_is_a_clear_error():
    with pytest.raises(ValueError, match=r"^error: scene setting background: 'wallpaper' is not one of room"):
        _scene("cluttered", background="wallpaper")


def test_dense_texture_covers_the_plane_in_millimetres():
    """The texture's size follows the extent and texel size; its colours obey the shares."""
    rng = np.random.default_rng(0)
    tex = dense_clutter.dense_clutter_texture(rng, (3000.0, 2000.0), 10.0, (30, 70, 200), (224, 172, 138))
    assert tex.shape == (200, 300, 3)
    _, sat = _hue_sat(tex)
    assert (sat >= 0.45).mean() > 0.6
