"""The head-skin cue: a float64 loop over particles, points and cameras as its reference, and its
sign on a skin mask drawn from a head that faces the cameras (its face skin, its hair not)."""

import numpy as np
import torch

from torchmocap.cues.head_skin import FACE, head_directions, head_skin_agreement, log_p_head_skin
from torchmocap.geometry.camera import StereoRig

W, H = 320, 240
RADIUS = 105.0


def _axes(yaw: float, pitch: float = 0.0) -> torch.Tensor:
    """Head frame (columns forward, left, up) in the camera frame (x right, y down, z forward):
    yaw 0 faces the cameras (forward = -z), pi faces away; pitch > 0 bows the head."""
    fwd0, left0, up0 = np.array([0.0, 0.0, -1.0]), np.array([1.0, 0.0, 0.0]), np.array([0.0, -1.0, 0.0])
    c, s = np.cos(yaw), np.sin(yaw)
    fwd, left = c * fwd0 + s * left0, -s * fwd0 + c * left0
    cp, sp = np.cos(pitch), np.sin(pitch)
    fwd, up = cp * fwd - sp * up0, sp * fwd + cp * up0
    return torch.tensor(np.stack((fwd, left, up), 1), dtype=torch.float64)


def _drawn_skin(rig, centre, axes, dirs_dense=4000):
    """``[2, 1, H, W]`` a skin mask drawn from the head: every seen point of a dense sphere whose
    head-frame direction is frontal below the forehead (x > 0.3, z < 0.45) marks its pixel."""
    k = torch.arange(dirs_dense, dtype=torch.float64) + 0.5
    z = 1 - 2 * k / dirs_dense
    phi = k * np.pi * (3 - np.sqrt(5))
    r = torch.sqrt(1 - z * z)
    d = torch.stack((r * torch.cos(phi), r * torch.sin(phi), z), -1)
    face = (d[:, 0] > 0.3) & (d[:, 2] < 0.45)
    n = d @ axes.T
    X = centre + RADIUS * n
    uv, depth = rig.project_with_depth(X)
    skin = np.zeros((2, 1, H, W), np.float32)
    for c, cam in enumerate(rig.cameras):
        towards = ((cam.center_world_mm - X) * n).sum(-1) > 0
        pts = uv[:, c][face & towards & (depth[:, c] > 0)].round().long().numpy()
        ok = (pts[:, 0] >= 0) & (pts[:, 0] < W) & (pts[:, 1] >= 0) & (pts[:, 1] < H)
        skin[c, 0, pts[ok, 1], pts[ok, 0]] = 1.0
    return torch.from_numpy(skin)


def _reference(skin, centres, axes, rig, dirs, labels, min_radius_px=0.0):
    """The cue by loops, float64, bilinear reads written out."""
    out = []
    for centre, R in zip(centres, axes):
        total, count = 0.0, 0
        for c, cam in enumerate(rig.cameras):
            depths, reads = [], []
            for d, label in zip(dirs, labels):
                nrm = R @ d
                X = centre + RADIUS * nrm
                uv, z = cam.project_with_depth(X[None])
                u, v, z = float(uv[0, 0]), float(uv[0, 1]), float(z[0])
                depths.append(z)
                if float(((cam.center_world_mm - X) * nrm).sum()) <= 0 or z <= 0 or not (0 <= u <= W - 1 and 0 <= v <= H - 1):
                    continue
                u0, v0 = int(np.floor(u)), int(np.floor(v))
                a, b = u - u0, v - v0
                m = skin[c, 0].double()
                get = lambda y, x: float(m[y, x]) if 0 <= y < H and 0 <= x < W else 0.0  # noqa: E731
                s = (1 - a) * (1 - b) * get(v0, u0) + a * (1 - b) * get(v0, u0 + 1) + \
                    (1 - a) * b * get(v0 + 1, u0) + a * b * get(v0 + 1, u0 + 1)
                reads.append(s if label > 0 else 1 - s)
            if RADIUS * float(cam.K[0, 0]) / max(np.mean(depths), 1.0) < min_radius_px:
                continue
            total += sum(reads)
            count += len(reads)
        out.append(2 * total / count - 1 if count else 0.0)
    return torch.tensor(out, dtype=torch.float64)


def test_against_a_loop():
    rig = StereoRig.paper_default(W, H)
    gen = torch.Generator().manual_seed(0)
    skin = (torch.rand(2, 1, H, W, generator=gen) > 0.5).double()
    centres = torch.tensor([[0.0, -300.0, 2500.0], [150.0, -200.0, 3000.0], [-100.0, 0.0, 4000.0]], dtype=torch.float64)
    axes = torch.stack((_axes(0.3), _axes(2.5, 0.4), _axes(-1.2, -0.2)))
    dirs, labels = head_directions(dtype=torch.float64)
    got = head_skin_agreement(skin, centres, axes, RADIUS, rig, dirs, labels, min_radius_px=12.0)
    want = _reference(skin, centres, axes, rig, dirs, labels, min_radius_px=12.0)
    assert got[2] == 0.0  # 105 mm at 4 m is 10 px: too small to say anything
    torch.testing.assert_close(got, want, atol=1e-9, rtol=0)


def test_a_face_towards_the_cameras_beats_the_back_of_the_head():
    rig = StereoRig.paper_default(W, H)
    centre = torch.tensor([40.0, -350.0, 2400.0], dtype=torch.float64)
    skin = _drawn_skin(rig, centre, _axes(0.0))
    dirs, labels = head_directions(dtype=torch.float64)
    assert (labels == FACE).sum() >= 5 and (labels != FACE).sum() >= 5
    poses = torch.stack((_axes(0.0), _axes(np.pi), _axes(0.0, 0.5), _axes(np.pi / 2)))
    a = head_skin_agreement(skin, centre.expand(4, 3), poses, RADIUS, rig, dirs, labels)
    # the pose drawn agrees best; turned away it agrees least (its crown still agrees); a bowed
    # head (its crown's hair seen above the face) and a side view lie in between
    assert a[0] > 0.8 and a[0] - a[1] > 0.8
    assert a[1] < a[3] < a[2] < a[0]
    torch.testing.assert_close(log_p_head_skin(a, 3.0), 3.0 * a)
    # a head drawn turned away (only its hair seen): the roles swap
    back = _drawn_skin(rig, centre, _axes(np.pi))
    b = head_skin_agreement(back, centre.expand(4, 3), poses, RADIUS, rig, dirs, labels)
    assert b[1] > 0.95 and b[0] < -0.5 and b[0] < b[2] < b[1]
