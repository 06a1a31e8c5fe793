"""Silhouette edges against an independent rendering of the cone (dense surface + OpenCV)."""

import math

import cv2
import numpy as np
import pytest
import torch

from torchmocap.body import BodyModel, SubjectMeasurements
from torchmocap.body.edges import SilhouetteEdges
from torchmocap.body.skeleton import Primitive
from torchmocap.geometry.camera import StereoRig

SUBJECT = SubjectMeasurements()


def cone(r1a, r2a, r1b, r2b, length=400.0):
    return Primitive("cone", "link", lambda s: (0.0, 0.0, 0.0), lambda s: (0.0, 0.0, length),
                     lambda s: (r1a, r2a), lambda s: (r1b, r2b), (0, 1, 0), "shirt")


def pose(rotvec, t):
    T = torch.eye(4)
    T[:3, :3] = torch.as_tensor(cv2.Rodrigues(np.asarray(rotvec, dtype=np.float64))[0], dtype=torch.float32)
    T[:3, 3] = torch.tensor(t, dtype=torch.float32)
    return T


def dense_surface(T, r1a, r2a, r1b, r2b, length=400.0, n=400):
    """Points on the lateral surface and both caps of the elliptic truncated cone, world frame."""
    s, t = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 2 * math.pi, n))
    r1 = r1a + (r1b - r1a) * s
    r2 = r2a + (r2b - r2a) * s
    # lateral axis y, depth axis x (= y cross z... sign irrelevant for the surface)
    pts = np.stack([r2 * np.sin(t), r1 * np.cos(t), length * s], -1).reshape(-1, 3)
    T = T.double().numpy()
    return pts @ T[:3, :3].T + T[:3, 3]


def silhouette_distance(rig, cam_index, surface, uv):
    """Signed distance (px) of ``uv`` points to the boundary of the projected convex solid."""
    cam = rig.cameras[cam_index]
    rvec = cv2.Rodrigues(cam.R_cam_world.numpy())[0]
    proj, _ = cv2.projectPoints(surface, rvec, cam.t_cam_world_mm.numpy(), cam.K.numpy(), cam.dist.numpy()[:5])
    hull = cv2.convexHull(proj.astype(np.float32))
    return np.array([cv2.pointPolygonTest(hull, (float(u), float(v)), True) for u, v in uv])


@pytest.mark.parametrize("radii, rotvec, t", [
    ((60.0, 60.0, 45.0, 45.0), (0.3, 0.2, 0.1), (100.0, -50.0, 2200.0)),  # tapered round cone
    ((150.0, 100.0, 150.0, 100.0), (1.2, -0.4, 0.3), (-80.0, 0.0, 2600.0)),  # elliptic cylinder
    ((50.0, 50.0, 40.0, 40.0), (0.1, 1.4, 0.0), (0.0, 100.0, 1800.0)),  # foreshortened
])
def test_edge_points_lie_on_rendered_silhouette(radii, rotvec, t):
    rig = StereoRig.paper_default()
    sampler = SilhouetteEdges([cone(*radii)], [0], SUBJECT, rig)
    T = pose(rotvec, t)
    edges = sampler(T[None, None])
    surface = dense_surface(T, *radii)
    for c in range(2):
        uv = edges.uv[0, c][edges.valid[0, c]].numpy()
        assert len(uv) > 50
        d = silhouette_distance(rig, c, surface, uv)
        assert np.abs(d).max() < 1.0, f"camera {c}: max distance {np.abs(d).max():.2f} px"


def test_edges_with_lens_distortion_follow_projected_contour():
    K = [[390.0, 0, 160], [0, 390, 120], [0, 0, 1]]
    rig = StereoRig.create(K, [-0.3, 0.1, 0.001, 0.001, 0.0], K, [-0.25, 0.05, 0, 0, 0],
                           cv2.Rodrigues(np.array([0.0, 0.02, 0.0]))[0], [-110.0, 0, 0], 320, 240)
    radii = (60.0, 60.0, 45.0, 45.0)
    T = pose((0.3, 0.2, 0.1), (450.0, -250.0, 2000.0))  # off-centre where distortion is strong
    sampler = SilhouetteEdges([cone(*radii)], [0], SUBJECT, rig)
    edges = sampler(T[None, None])
    surface = dense_surface(T, *radii)
    for c in range(2):
        uv = edges.uv[0, c][edges.valid[0, c]].numpy()
        d = silhouette_distance(rig, c, surface, uv)
        assert np.abs(d).max() < 1.0


@pytest.mark.parametrize("end_y, capped", [(0.0, "a"), (700.0, "a"), (-900.0, "a"), (-700.0, "b"), (900.0, "b")],
                         ids=["edge-on", "from-above", "from-below", "top-from-below", "top-from-above"])
def test_cap_arc_lies_on_the_rendered_silhouette(end_y, capped):
    import dataclasses

    rig = StereoRig.paper_default()
    radii = (60.0, 45.0, 50.0, 40.0)
    sampler = SilhouetteEdges([dataclasses.replace(cone(*radii), caps=(capped,))], [0], SUBJECT, rig)
    assert sampler.caps_sampled == [("cone", capped)]
    # axis up the image (link z -> world -y), end A at height end_y (y down; cameras at y = 0)
    T = pose((math.pi / 2, 0.0, 0.0), (30.0, end_y, 2500.0))
    edges = sampler(T[None, None])
    cap = sampler.line_of_point >= 2  # the rim's outer arc: two lines through its outer point
    assert int(cap.sum()) >= 20
    surface = dense_surface(T, *radii)
    for c in range(2):
        uv = edges.uv[0, c][cap].numpy()
        d = silhouette_distance(rig, c, surface, uv)
        # two chords through the outer point stand for the half ellipse: 0.41 r2 sin(elevation) off
        # at most (~0.9 px here); the chord alone would be r2 sin(elevation) off (~2 px)
        tol = 1.0 if end_y == 0 else 1.5
        assert np.abs(d).max() < tol, f"camera {c}: cap points {np.abs(d).max():.2f} px off the silhouette"
        assert np.ptp(uv[:, 0]) > 10  # across the end


def test_spacing_and_static_shapes():
    model = BodyModel()
    rig = StereoRig.paper_default()
    sampler = model.edge_sampler(rig, spacing_px=1.0, min_distance_mm=1500.0)
    q = model.rest_pose[None].repeat(3, 1)
    q[1, 2] = 1500.0  # closest distance: spacing must stay at or under ~1 px
    q[2, 2] = 5000.0
    e = sampler(model.forward(q).link_poses, with_normals=True)
    assert e.uv.shape == (3, 2, sampler.num_points, 2) and e.valid.shape == (3, 2, sampler.num_points)
    assert e.part_index.shape == (sampler.num_points,)
    assert sampler.caps_sampled == [("waist", "a")]  # the shirt's hem
    start = 0
    for n in sampler.points_per_line:  # contour lines, then the hem's chord
        line = e.uv[1, 0, start:start + n]
        step = torch.linalg.norm(line[1:] - line[:-1], dim=-1)
        assert step.max() <= 1.05
        start += n
    assert start == sampler.num_points
    assert torch.allclose(torch.linalg.norm(e.normal, dim=-1), torch.ones(3, 2, sampler.num_points), atol=1e-5)


def test_points_outside_or_behind_are_invalid():
    model = BodyModel()
    rig = StereoRig.paper_default()
    q = model.rest_pose[None].repeat(3, 1)
    q[1, 0] = 1400.0  # shifted right: partly out of the image
    q[2, 2] = 800.0   # very close: torso fills/overflows the image
    e = model.edges(q, rig)
    assert e.valid[0].all()
    u = e.uv[..., 0]
    inside = (u >= -0.5) & (u <= rig.width - 0.5) & (e.uv[..., 1] >= -0.5) & (e.uv[..., 1] <= rig.height - 0.5)
    assert torch.equal(e.valid, inside)
    assert not e.valid[1].all() and e.valid[1].any()
    # a part behind the left camera is invalid there
    T = pose((0, 0, 0), (0.0, 0.0, -500.0))
    behind = SilhouetteEdges([cone(50, 50, 50, 50)], [0], SUBJECT, rig)(T[None, None])
    assert not behind.valid.any()


def test_gradients_flow_from_edge_points_to_q():
    model = BodyModel()
    rig = StereoRig.paper_default()
    q = model.rest_pose[None].repeat(2, 1).requires_grad_(True)
    e = model.edges(q, rig)
    (e.uv * torch.randn_like(e.uv)).sum().backward()
    g = q.grad
    assert torch.isfinite(g).all()
    moving = [n for n in model.dof_names if not n.startswith("neck")]  # the head has no shirt edges
    for name in moving:
        assert g[:, model.dof_names.index(name)].abs().sum() > 0, name
