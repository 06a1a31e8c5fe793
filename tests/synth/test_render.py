"""The independent stereo ray caster: analytic geometry, rays vs the camera model, body looks."""
from pathlib import Path

import numpy as np
import pytest
import torch

from torchmocap.geometry.camera import PinholeCamera, StereoRig
from torchmocap.synth.avatar import PART, SKIN_PARTS, body_primitives
from torchmocap.synth.keypoints import ALL_KEYPOINTS
from torchmocap.synth.raycast import CameraModel, Ellipsoid, RoundCone, camera_rays, rig_cameras
from torchmocap.synth.render import Backdrop, StereoRenderer

W, H = 160, 120
K = np.array([[195.0, 0.0, 79.5], [0.0, 195.0, 59.5], [0.0, 0.0, 1.0]])
DIST = np.array([-0.06, 0.02, 0.001, -0.0008, 0.0, 0.0, 0.0, 0.0])


def _one_camera(dist=DIST):
    return CameraModel(K, np.asarray(dist, float), W, H)


def test_rays_reproject_through_the_tracker_camera_model():
    """A pixel's ray projected by torchmocap.geometry.camera lands back on that pixel (distortion incl.)."""
    rays = camera_rays(_one_camera())
    cam = PinholeCamera.create(K, DIST, W, H)
    uv = cam.project(torch.from_numpy(rays * 2500.0))
    vv, uu = np.mgrid[0:H, 0:W]
    err = np.abs(uv.numpy() - np.stack((uu, vv), -1)).max()
    assert err < 1e-4


def test_keypoint_names_follow_the_tracker_order():
    from torchmocap.body import JOINT_NAMES

    assert ALL_KEYPOINTS[:11] == tuple(JOINT_NAMES)


def _ray_sphere_depth(d, c, r):
    """Analytic z of the first hit of unit rays d [...,3] from the origin with sphere (c, r)."""
    b = d @ c
    disc = b * b - (c @ c - r * r)
    t = np.where(disc >= 0, b - np.sqrt(np.maximum(disc, 0)), np.inf)
    return t * d[..., 2], disc >= 0


def test_sphere_depth_matches_the_analytic_formula():
    cam = _one_camera()
    r = StereoRenderer([cam], Backdrop(wall_z_mm=9000.0))
    c, rad = np.array([150.0, -80.0, 2000.0]), 300.0
    sphere = Ellipsoid(c, np.eye(3), np.full(3, rad), PART["face"], np.ones(3))
    res = r.render([sphere], np.eye(4)[None])
    z_ref, hit = _ray_sphere_depth(camera_rays(cam), c, rad)
    assert hit.sum() > 1000
    np.testing.assert_allclose(res.depth_mm[0][hit], z_ref[hit], rtol=0, atol=1e-6)
    assert np.all(res.part[0][hit] == PART["face"]) and np.all(res.part[0][~hit] == -1)
    wall_z = res.depth_mm[0][~hit]
    np.testing.assert_allclose(wall_z, 9000.0, rtol=1e-9)


def _inside_round_cone(p, a, b, ra, rb, warp=None):
    """Brute force: the round cone is the union of spheres (a + s (b - a), ra + s (rb - ra))."""
    if warp is not None:
        p, b, a = (p - a) @ warp.T, warp @ (b - a), np.zeros(3)
    s = np.linspace(0.0, 1.0, 241)
    centres = a + s[:, None] * (b - a)
    radii = ra + s * (rb - ra)
    dist = np.linalg.norm(p[..., None, :] - centres, axis=-1) - radii
    return (dist <= 0).any(-1)


@pytest.mark.parametrize("warped", [False, True])
def test_round_cone_first_hit_matches_brute_force(warped):
    rng = np.random.default_rng(1)
    a, b = np.array([-40.0, 60.0, 2400.0]), np.array([120.0, -150.0, 2550.0])
    ra, rb = 90.0, 45.0
    warp = None
    if warped:
        Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        warp = np.diag([1.0, 1.0 / 0.6, 1.0]) @ Q.T  # elliptic cross section (60% deep)
    cone = RoundCone(a, b, ra, rb, PART["torso"], np.ones(3), warp=warp)
    # rays from the origin toward random points near the shape
    targets = (a + b) / 2 + rng.normal(scale=100.0, size=(120, 3))
    d = targets / np.linalg.norm(targets, axis=1, keepdims=True)
    t, n, _, _ = cone.intersect(np.zeros(3), d)
    ts = np.linspace(2150.0, 2750.0, 1201)  # 0.5 mm steps
    for k in range(len(d)):
        inside = _inside_round_cone(ts[:, None] * d[k], a, b, ra, rb, warp)
        if inside.any():
            t_ref = ts[np.argmax(inside)]
            assert t[k] == pytest.approx(t_ref, abs=0.8), k
            # the normal points back toward the camera at the entry point
            assert n[k] @ d[k] < 0
        else:
            assert not np.isfinite(t[k]) or np.min(np.abs(ts - t[k])) < 1.0  # grazing
    assert np.isfinite(t).sum() > 30


def test_nearest_hit_occludes():
    cam = _one_camera(np.zeros(8))
    r = StereoRenderer([cam])
    far = Ellipsoid(np.array([0.0, 0.0, 3000.0]), np.eye(3), np.full(3, 400.0), PART["torso"], np.ones(3))
    near = Ellipsoid(np.array([0.0, 0.0, 2000.0]), np.eye(3), np.full(3, 100.0), PART["left_hand"], np.ones(3))
    for order in ([far, near], [near, far]):
        res = r.render(order, np.eye(4)[None])
        assert res.part[0, 60, 80] == PART["left_hand"]
        assert res.depth_mm[0, 60, 80] == pytest.approx(1900.0, abs=0.5)
        assert res.part[0, 60, 60] == PART["torso"]


def _rest_keypoints():
    from torchmocap.body import BodyModel

    model = BodyModel()
    pose = model.forward(model.rest_pose[None])
    return pose.keypoints_mm[0].double().numpy(), pose.link_poses[0, model.link_names.index("head"), :3, :3].double().numpy()


def test_body_is_shirt_and_skin_where_it_should_be():
    rig = StereoRig.paper_default(W, H)
    cams, poses = rig_cameras(rig)
    r = StereoRenderer(cams, Backdrop())
    kp, head_R = _rest_keypoints()
    res = r.render(body_primitives(kp, head_axes=head_R), poses)
    uv = rig.project(torch.from_numpy(kp)).numpy()  # [K, C, 2]
    names = list(ALL_KEYPOINTS)
    for c in range(2):
        at = lambda j: res.part[c, int(round(uv[j, c, 1])), int(round(uv[j, c, 0]))]  # noqa: E731
        assert at(names.index("left_hand")) == PART["left_hand"]
        assert at(names.index("right_hand")) == PART["right_hand"]
        assert at(names.index("head")) == PART["face"]  # facing the camera: the face covers the centre
        assert at(names.index("left_elbow")) in (PART["left_upper_arm"], PART["left_forearm"])
        assert at(names.index("pelvis")) in (PART["torso"], PART["trousers"])
    # the face blob's centroid is not the projected head centre (hair covers the top)
    face = np.argwhere(res.part[0] == PART["face"])
    head_v = uv[names.index("head"), 0, 1]
    assert face[:, 0].mean() > head_v + 0.5
    skin = np.isin(res.part, SKIN_PARTS).sum()
    shirt = np.isin(res.part, [PART["torso"], PART["left_upper_arm"], PART["right_forearm"]]).sum()
    assert shirt > 3 * skin > 0
    # the shirt is blue
    rgb = res.rgb[0][res.part[0] == PART["torso"]]
    assert np.all(rgb[:, 2] > rgb[:, 0] + 20)


def test_stereo_disparity_and_distortion_consistent_with_calibration():
    """The rendered hand sits where torchmocap.geometry.camera projects it in BOTH cameras of a
    non-parallel, distorted rig."""
    R = cv2_rodrigues([0.0, 0.02, 0.005])
    rig = StereoRig.create(K, DIST[:5], K, DIST[:5] * 0.8, R, [-110.0, 1.0, 2.0], W, H)
    cams, poses = rig_cameras(rig)
    r = StereoRenderer(cams)
    kp, head_R = _rest_keypoints()
    res = r.render(body_primitives(kp, head_axes=head_R), poses)
    uv = rig.project(torch.from_numpy(kp)).numpy()
    for c in range(2):
        for name in ("left_hand", "right_hand"):
            u, v = uv[ALL_KEYPOINTS.index(name), c]
            blob = np.argwhere(res.part[c] == PART[name])
            centre = blob.mean(0)[::-1]
            assert np.linalg.norm(centre - (u, v)) < 2.5


def cv2_rodrigues(rvec):
    import cv2

    return cv2.Rodrigues(np.asarray(rvec, float))[0]


# ---------------------------------------------------------------------------------------------
# Whole scenes written as sequence folders (small: 160 x 120, 10 frames)

SEQ_W, SEQ_H, SEQ_N, FPS = 160, 120, 10, 30.0


@pytest.fixture(scope="module")
def wave():
    from torchmocap.synth.motion import load_motion

    return load_motion("procedural:wave", fps=FPS, seconds=SEQ_N / FPS)


@pytest.fixture(scope="module")
def clean_seq(tmp_path_factory, wave):
    from torchmocap.synth.scene import make_scene

    out = tmp_path_factory.mktemp("clean") / "seq"
    return make_scene("procedural:wave", "clean", SEQ_N / FPS, 0, out, SEQ_W, SEQ_H, FPS, motion=wave,
                      contact_sheet_frames=4)


@pytest.fixture(scope="module")
def hard_seqs(tmp_path_factory, wave):
    from torchmocap.synth.scene import make_scene

    root = tmp_path_factory.mktemp("hard")
    return [make_scene("procedural:wave", "hard", SEQ_N / FPS, seed, root / name, SEQ_W, SEQ_H, FPS, motion=wave)
            for name, seed in (("a", 5), ("b", 5), ("c", 6))]


def _is_skin(rgb):
    import cv2

    hsv = cv2.cvtColor(np.ascontiguousarray(rgb, dtype=np.uint8).reshape(-1, 1, 3), cv2.COLOR_RGB2HSV).reshape(rgb.shape)
    h, s, v = hsv[..., 0].astype(int), hsv[..., 1].astype(int), hsv[..., 2].astype(int)
    return (h <= 25) & (s >= 50) & (s <= 200) & (v >= 70)


def _is_shirt(rgb):
    rgb = rgb.astype(int)
    return (rgb[..., 2] > rgb[..., 0] + 40) & (rgb[..., 2] > rgb[..., 1] + 30)


def test_scene_reloads_through_open_sequence(clean_seq):
    import cv2
    from torchmocap.sources import open_sequence

    seq = open_sequence(clean_seq)
    assert seq.num_frames == SEQ_N and seq.fps == FPS and seq.image_size == (SEQ_W, SEQ_H)
    fs = cv2.FileStorage(str(clean_seq / "calib.yaml"), cv2.FILE_STORAGE_READ)
    assert fs.isOpened() and int(fs.getNode("image_width").real()) == SEQ_W
    T = fs.getNode("T").mat().ravel()
    assert abs(T[0] + 110.0) < 1e-9 and np.linalg.norm(fs.getNode("D1").mat()) > 0  # distorted lens
    R = fs.getNode("R").mat()
    assert 0 < np.degrees(np.arccos((np.trace(R) - 1) / 2)) < 3  # slightly non-parallel
    fs.release()
    J = seq.truth_joints_mm
    assert J.shape == (SEQ_N, 11, 3) and np.isfinite(J).all()
    names, q = seq.truth_poses
    assert names[:3] == ["root_tx", "root_ty", "root_tz"] and q.shape == (SEQ_N, 17)
    assert seq.meta["seed"] == 0 and seq.meta["level"] == "clean" and seq.meta["scene"]["width"] == SEQ_W
    assert seq.subject.shoulder_width > 0
    assert (clean_seq / "contact_sheet.png").is_file()
    frames = list(seq)
    assert all(f.left.shape == (SEQ_H, SEQ_W, 3) and not f.missing for f in frames)


def test_truth_projects_onto_skin_and_shirt(clean_seq):
    """Hands project onto skin pixels, the head's projected disc holds skin (the face) and the
    elbows onto the shirt, in both images of every frame."""
    from torchmocap.sources import open_sequence

    seq = open_sequence(clean_seq)
    J = torch.from_numpy(seq.truth_joints_mm)
    uv = seq.rig.project(J).numpy()  # [T, 11, C, 2]
    z = J[..., 2].numpy()
    f = float(seq.rig.left.K[0, 0])
    names = list(ALL_KEYPOINTS)
    vv, uu = np.mgrid[0:SEQ_H, 0:SEQ_W]
    for frame in seq:
        for c, img in enumerate((frame.left, frame.right)):
            skin, shirt = _is_skin(img), _is_shirt(img)
            for j in ("left_hand", "right_hand"):
                u, v = np.rint(uv[frame.index, names.index(j), c]).astype(int)
                assert skin[v - 1:v + 2, u - 1:u + 2].any(), (frame.index, c, j)
            for j in ("left_elbow", "right_elbow", "left_shoulder", "right_shoulder"):
                u, v = np.rint(uv[frame.index, names.index(j), c]).astype(int)
                assert shirt[v - 1:v + 2, u - 1:u + 2].any(), (frame.index, c, j)
            h = names.index("head")
            u, v = uv[frame.index, h, c]
            r = 0.8 * seq.subject.head_radius * f / z[frame.index, h]
            disc = (uu - u) ** 2 + (vv - v) ** 2 <= r * r
            assert skin[disc].mean() > 0.3, (frame.index, c)


def _files(root):
    return {p.relative_to(root): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_same_seed_identical_files_different_seed_different(hard_seqs):
    a, b, c = (_files(p) for p in hard_seqs)
    assert a.keys() == b.keys() and len(a) == 2 * SEQ_N + 6
    for k in a:
        assert a[k] == b[k], k
    differ = [k for k in a if k.suffix == ".png" and a[k] != c[k]]
    assert len(differ) == 2 * SEQ_N  # other clutter and noise
    assert a[Path("truth/joints.csv")] != c[Path("truth/joints.csv")]  # another rig path


def test_moving_rig_truth_is_in_the_moving_camera_frame(hard_seqs, wave):
    from torchmocap.body import BodyModel
    from torchmocap.sources import open_sequence

    seq = open_sequence(hard_seqs[0])
    assert seq.meta["rig_moving"] and seq.meta["scene"]["motion_blur_samples"] == 3
    Trig = seq.truth_rig_poses
    assert np.allclose(Trig[0], np.eye(4))
    assert np.abs(Trig[-1, :3, 3]).max() > 0.01  # it moved
    world = wave.keypoints_mm.double().numpy()
    expect = np.einsum("tij,tkj->tki", Trig[:, :3, :3], world) + Trig[:, None, :3, 3]
    np.testing.assert_allclose(seq.truth_joints_mm, expect, atol=2e-3)
    names, q = seq.truth_poses
    model = BodyModel(seq.subject)
    kp = model.keypoints(torch.as_tensor(q, dtype=torch.float32)).double().numpy()
    np.testing.assert_allclose(kp, seq.truth_joints_mm, atol=0.5)


def test_levels_differ_as_described(tmp_path, wave):
    from torchmocap.synth.scene import SceneConfig, build_scene

    imgs = {}
    for level in ("clean", "cluttered"):
        cfg = SceneConfig.for_level(level, width=SEQ_W, height=SEQ_H, seconds=SEQ_N / FPS)
        imgs[level] = build_scene(cfg, wave).render_frame(0)[0].astype(float)
    gy = lambda im: np.abs(np.diff(im.mean(-1), axis=0))  # noqa: E731
    border = np.s_[:40, :30]  # top-left corner: background only
    assert gy(imgs["clean"])[border].max() < 2.0
    assert gy(imgs["cluttered"]).mean() > 2 * gy(imgs["clean"]).mean()
    with pytest.raises(ValueError, match="unknown scene level"):
        SceneConfig.for_level("medium")


def test_config_round_trips_through_meta(clean_seq):
    import yaml
    from torchmocap.synth.scene import SceneConfig

    meta = yaml.safe_load((clean_seq / "meta.yaml").read_text())
    cfg = SceneConfig.from_dict(meta["scene"])
    assert cfg == SceneConfig.for_level("clean", width=SEQ_W, height=SEQ_H, fps=FPS, seconds=SEQ_N / FPS, seed=0)
    with pytest.raises(ValueError, match="unknown scene setting"):
        SceneConfig.from_dict({"colour": 1})


def test_make_dataset_cli(tmp_path):
    import importlib.util

    from torchmocap.sources import open_sequence

    path = Path(__file__).resolve().parents[2] / "scripts" / "make_dataset.py"
    spec = importlib.util.spec_from_file_location("make_dataset", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    out = tmp_path / "seq"
    rc = mod.main(["--motion", "procedural:reach", "--scene", "cluttered", "--seconds", "0.2", "--seed", "4",
                   "--out", str(out), "--size", "96x72", "--fps", "30", "--contact-sheet", "--quiet"])
    assert rc == 0
    seq = open_sequence(out)
    assert seq.num_frames == 6 and seq.image_size == (96, 72) and (out / "contact_sheet.png").is_file()
    assert mod.main(["--motion", "procedural:nope", "--out", str(tmp_path / "x"), "--quiet"]) == 2
