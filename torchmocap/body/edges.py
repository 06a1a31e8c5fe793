"""Silhouette edges of the body's cone primitives in each camera (docs/conventions.md).

For an elliptic truncated cone from A to B with cross-section axes e1 (lateral) and e2 (depth)
and radii (r1, r2), the contour generator seen from camera centre O is where the surface
normal is perpendicular to the view vector w = O - M (M the axis midpoint). On the ellipse
p(t) = r1 cos t e1 + r2 sin t e2 the normal is ∝ (cos t / r1) e1 + (sin t / r2) e2, so
(cos t, sin t) ∝ ±(w·e2 / r2, -w·e1 / r1). For round cones this is the
n = normalise((B - A) x (M - O)). The two contour lines A ± offset_A -> B ± offset_B, and for
a part with a cap (``Primitive.caps``: a garment boundary across an end, the shirt's hem) the
outer arc of that end's rim, as two lines A + offset_A -> R_A -> A - offset_A through the rim
point R_A a quarter turn on from the contour points (on the side whose half of the rim projects
outside the part), are sampled in *undistorted normalised* coordinates (where a 3D line stays a
line) by one matrix product with a fixed weight matrix, then distorted and mapped to pixels.
Seen edge-on the arc is the chord A ± offset_A; seen from above or below it bulges past the
chord by up to r_depth x sin(elevation) (~3 px for a hem 0.5 m below the cameras at 2.5 m), and
the two lines stay within 0.41 of that of the true half ellipse.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from torchmocap.geometry.camera import StereoRig
from torchmocap.body.skeleton import Primitive
from torchmocap.body.subject import SubjectMeasurements

__all__ = ["CORNERS_PER_PART", "EdgeSamples", "SilhouetteEdges"]

CORNERS_PER_PART = 6
"""Line end points of a part: A +- o_A, B +- o_B (contour), and the outer rim points R_A, R_B."""


def _distort_xy(x: torch.Tensor, y: torch.Tensor, dist_8c: torch.Tensor):
    """OpenCV distortion of normalised ``x, y`` with coefficients ``dist_8c [8, ...]``, each of
    the 8 broadcast against x (``[8, C]`` for ``x [..., C]``; ``EdgeGrid``: ``[8, C, 1, 1, 1]``
    for its camera-first ``[C, lines, K, N]``).

    The same model as ``camera.distort_normalized``, written on separate contiguous x and y with
    per-camera coefficients broadcast (elementwise ops on strided views of interleaved xy were
    the slowest part of edge sampling).
    """
    k1, k2, p1, p2, k3, k4, k5, k6 = dist_8c
    xx, yy, xy2 = x * x, y * y, 2 * x * y
    r2 = xx + yy
    radial = (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
    xd = x * radial + p1 * xy2 + p2 * (r2 + 2 * xx)
    yd = y * radial + p1 * (r2 + 2 * yy) + p2 * xy2
    return xd, yd


@dataclass(frozen=True)
class EdgeSamples:
    """Sampled silhouette edge points for N configurations and C cameras.

    Attributes:
        uv: ``[N, C, P, 2]`` pixels (distorted, pixel centres at integers); may be a permuted
            view of ``[P, 2, N, C]`` storage (the fast GEMM layout), not contiguous.
        normal: ``[N, C, P, 2]`` unit image normals of the projected contour lines, or None
            when not asked for.
        valid: ``[N, C, P]`` bool: in front of the camera and inside the image.
        part_index: ``[P]`` index into ``SilhouetteEdges.part_names`` of each point.
    """

    uv: torch.Tensor
    normal: torch.Tensor
    valid: torch.Tensor
    part_index: torch.Tensor


class SilhouetteEdges(torch.nn.Module):
    """Edge sampler for a fixed set of cone primitives (static shapes: fixed P per part).

    Args:
        primitives: cone primitives producing edges (e.g. the shirt parts).
        link_index: index of each primitive's link in the model's link poses.
        subject: measurements giving the cone geometry.
        rig: the cameras (fixes the number of points per part through the focal length).
        spacing_px: target spacing of edge points at ``min_distance_mm``.
        min_distance_mm: the closest distance the subject is expected at.
    """

    def __init__(self, primitives: list[Primitive], link_index: list[int], subject: SubjectMeasurements,
                 rig: StereoRig, spacing_px: float = 1.0, min_distance_mm: float = 1500.0):
        super().__init__()
        if not primitives:
            raise ValueError("no primitives produce edges")
        f = lambda fn: torch.tensor([fn(p) for p in primitives], dtype=torch.float32)  # noqa: E731
        a = f(lambda p: p.a(subject))
        b = f(lambda p: p.b(subject))
        e1 = f(lambda p: p.lateral_axis)
        axis = torch.nn.functional.normalize(b - a, dim=-1)
        e1 = torch.nn.functional.normalize(e1 - (e1 * axis).sum(-1, keepdim=True) * axis, dim=-1)
        e2 = torch.cross(axis, e1, dim=-1)
        self.part_names = [p.name for p in primitives]
        self.register_buffer("a", a)
        self.register_buffer("b", b)
        self.register_buffer("e1", e1)
        self.register_buffer("e2", e2)
        self.register_buffer("radii_a", f(lambda p: p.radii_a(subject)))
        self.register_buffer("radii_b", f(lambda p: p.radii_b(subject)))
        self.register_buffer("link_index", torch.tensor(link_index))

        focal = max(float(rig.left.K[0, 0]), float(rig.right.K[0, 0]), float(rig.left.K[1, 1]), float(rig.right.K[1, 1]))
        # Lines, as (part, from corner, to corner). Corners of a part (CORNERS_PER_PART): 0 = A + o_A,
        # 1 = A - o_A, 2 = B + o_B, 3 = B - o_B (o: the contour offset), 4 = R_A, 5 = R_B (the
        # outer point of each end's rim, see contour_endpoints). Every part has its two contour
        # lines (0 -> 2, 1 -> 3: lines 2 p and 2 p + 1); a part with a cap (a garment boundary
        # across an end, e.g. the shirt's hem) adds the rim's outer arc at that end as two lines
        # through R, after all contour lines (0 -> 4 -> 1 at A, 2 -> 5 -> 3 at B).
        lines = [(part, side, 2 + side) for part in range(len(primitives)) for side in range(2)]
        self.caps_sampled = []
        for part, prim in enumerate(primitives):
            for end in prim.caps:
                if end not in ("a", "b"):
                    raise ValueError(f"primitive '{prim.name}': caps must name the ends 'a' or 'b', got {end!r}")
                plus, minus, rim = (0, 1, 4) if end == "a" else (2, 3, 5)
                lines += [(part, plus, rim), (part, rim, minus)]
                self.caps_sampled.append((prim.name, end))
        self.line_part = [ln[0] for ln in lines]
        P6 = CORNERS_PER_PART
        self.register_buffer("line_corners", torch.tensor([[P6 * ln[0] + ln[1], P6 * ln[0] + ln[2]] for ln in lines]))
        # 10% headroom: a contour line is a little longer than the axis when the cone tapers or
        # tilts; a rim line (contour point -> outer point) is at most sqrt(r1^2 + r2^2)
        axis_mm = 1.1 * torch.linalg.norm(b - a, dim=-1)
        rim_mm = lambda part, corner: 1.1 * float(torch.linalg.norm(  # noqa: E731
            (self.radii_a if corner in (0, 1, 4) else self.radii_b)[part]))
        line_mm = [float(axis_mm[part]) if to == 2 + fr else rim_mm(part, fr) for part, fr, to in lines]
        counts = [max(2, math.ceil(length * focal / min_distance_mm / spacing_px) + 1) for length in line_mm]
        cams = rig.cameras
        self.has_distortion = any(bool((c.dist != 0).any()) for c in cams)
        # Each contour line is a line in undistorted normalised coordinates. Without distortion
        # its two end points are mapped to pixels and interpolated; with distortion, K knots
        # along it are distorted and the points interpolated piecewise linearly between them
        # (4 segments: the bending of a ~100 px line by mild distortion is far below a pixel).
        self.knots = 5 if self.has_distortion else 2
        knot_tau = torch.linspace(0.0, 1.0, self.knots)
        # The weight matrix maps the knots stacked line-major [line 0 knot 0, line 0 knot 1, ...,
        # line 1 knot 0, ...] to points.
        cols, line_of_point, part_of_point = [], [], []
        num_lines = len(lines)
        K = self.knots
        for line, n in enumerate(counts):
            tau = torch.linspace(0.0, 1.0, n) * (K - 1)
            seg = tau.floor().clamp(max=K - 2).long()
            frac = tau - seg
            w = torch.zeros(K * num_lines, n)
            w[K * line + seg, torch.arange(n)] = 1 - frac
            w[K * line + seg + 1, torch.arange(n)] += frac
            cols.append(w)
            line_of_point += [line] * n
            part_of_point += [self.line_part[line]] * n
        self.register_buffer("knot_tau", knot_tau)
        self.register_buffer("weights", torch.cat(cols, dim=1))  # [knots * lines, P]
        self.register_buffer("line_of_point", torch.tensor(line_of_point))
        self.register_buffer("part_index", torch.tensor(part_of_point))
        self.points_per_line = counts
        self.points_per_part = [sum(n for n, p in zip(counts, self.line_part) if p == part)
                                for part in range(len(primitives))]
        self.num_points = int(self.weights.shape[1])

        self.register_buffer("R_cam", torch.stack([c.R_cam_world for c in cams]).float())  # [C, 3, 3]
        self.register_buffer("t_cam", torch.stack([c.t_cam_world_mm for c in cams]).float())  # [C, 3]
        self.register_buffer("centers", torch.stack([c.center_world_mm for c in cams]).float())
        self.register_buffer("K", torch.stack([c.K for c in cams]).float())
        self.register_buffer("dist", torch.stack([c.dist for c in cams]).float())
        self.register_buffer("image_size", torch.tensor([[c.width, c.height] for c in cams], dtype=torch.float32))
        self.same_image_size = len({(c.width, c.height) for c in cams}) == 1
        self.image_wh = (float(cams[0].width), float(cams[0].height))
        self.min_depth_mm = 10.0

    def contour_endpoints(self, link_poses: torch.Tensor) -> torch.Tensor:
        """``link_poses [N, L, 4, 4]`` -> the lines' end points in world ``[N, C, lines, 2, 3]``
        (contour lines, then the caps' rim lines)."""
        R = link_poses[:, self.link_index, :3, :3]  # [N, Pr, 3, 3]
        t = link_poses[:, self.link_index, :3, 3]
        # R @ v for tiny 3-vectors: elementwise products beat batched 3x3 matmuls on the CPU
        rot = lambda v: (R * v[None, :, None, :]).sum(-1)  # noqa: E731
        A = rot(self.a) + t
        B = rot(self.b) + t
        e1 = rot(self.e1)
        e2 = rot(self.e2)
        M = 0.5 * (A + B)
        w = self.centers[:, None, :] - M[:, None]  # [N, C, Pr, 3]
        w1 = (w * e1[:, None]).sum(-1)
        w2 = (w * e2[:, None]).sum(-1)

        def contour_and_rim(radii):  # [Pr, 2] -> two [N, C, Pr, 3]
            """The contour offset at angle t, (r1 cos t, r2 sin t), and the rim point a quarter
            turn on, (-r1 sin t, r2 cos t): on the camera's side (its dot with w is > 0)."""
            r1, r2 = radii[:, 0], radii[:, 1]
            cs = torch.stack((w2 / r2, -w1 / r1), dim=-1)
            cs = cs / torch.linalg.norm(cs, dim=-1, keepdim=True).clamp(min=1e-12)
            cos_t, sin_t = cs[..., 0], cs[..., 1]
            along = lambda c1, c2: c1[..., None] * e1[:, None] + c2[..., None] * e2[:, None]  # noqa: E731
            return along(r1 * cos_t, r2 * sin_t), along(-r1 * sin_t, r2 * cos_t)

        (oa, rim_a), (ob, rim_b) = contour_and_rim(self.radii_a), contour_and_rim(self.radii_b)
        # The rims' outer points: the near rim point flipped to the far side where that half of
        # the rim projects inside the part: with the camera on the B side of A's rim plane, A's
        # near half is the outer one (a hem seen from above); with the camera on the B side of
        # B's rim plane, B's far half.
        u = (B - A)[:, None]  # [N, 1, Pr, 3]
        side_a = (u * (self.centers[:, None, :] - A[:, None])).sum(-1, keepdim=True).sign()  # [N, C, Pr, 1]
        side_b = (u * (self.centers[:, None, :] - B[:, None])).sum(-1, keepdim=True).sign()
        A, B = A[:, None], B[:, None]
        corners = torch.stack((A + oa, A - oa, B + ob, B - ob, A + side_a * rim_a, B - side_b * rim_b),
                              dim=-2)  # [N, C, Pr, 6, 3]
        N, C = corners.shape[:2]
        return corners.reshape(N, C, -1, 3)[:, :, self.line_corners]  # [N, C, lines, 2, 3]

    def forward(self, link_poses: torch.Tensor, with_normals: bool = False) -> EdgeSamples:
        """``link_poses [N, L, 4, 4]`` (T_world_link) -> ``EdgeSamples`` with P = ``num_points``.

        Image normals are computed only when ``with_normals`` (the Eq. 1 search needs them).
        """
        ends = self.contour_endpoints(link_poses)  # [N, C, lines, 2, 3]
        N, C = ends.shape[:2]
        flat = ends.reshape(N, C, -1, 3)  # [N, C, 2 * lines, 3]: start, end of each line
        Xc = flat @ self.R_cam.transpose(-1, -2) + self.t_cam[:, None]
        z = Xc[..., 2:]
        xy = Xc[..., :2] / z.clamp(min=self.min_depth_mm)  # [N, C, 2 * lines, 2]
        behind = (z <= self.min_depth_mm).reshape(N, C, -1, 2).any(-1)  # [N, C, lines]
        f = torch.stack((self.K[:, 0, 0], self.K[:, 1, 1]), -1)[None, :, None]  # [1, C, 1, 2]
        lines = xy.shape[2] // 2
        ends = xy.view(N, C, lines, 2, 2)
        tau = self.knot_tau[:, None]  # [K, 1]
        knots = ends[:, :, :, :1] * (1 - tau) + ends[:, :, :, 1:] * tau  # [N, C, lines, K, 2]
        knots = knots.permute(2, 3, 4, 0, 1).reshape(lines * self.knots, 2, N, C)  # x, y contiguous
        x, y = knots[:, 0], knots[:, 1]
        if self.has_distortion:
            x, y = _distort_xy(x, y, self.dist.T)  # coefficients broadcast over the camera axis
        u = x * self.K[:, 0, 0] + self.K[:, 0, 2]
        v = y * self.K[:, 1, 1] + self.K[:, 1, 2]
        # A line with an end behind the camera is moved far outside the image, so the one
        # inside-the-image test below also masks it (no per-point gather of a depth mask).
        far = behind.permute(2, 0, 1).repeat_interleave(self.knots, dim=0)  # [lines * K, N, C]
        u = torch.where(far, -1e6, u)
        knots_px = torch.stack((u, v), 1).reshape(lines * self.knots, -1)  # [lines * K, 2 * N * C]
        # one GEMM [P, lines * K] @ [lines * K, 2 * N * C]; this orientation ran 4x faster than
        # the transposed one with MKL, and leaves u and v contiguous
        uv_pxnc = (self.weights.T @ knots_px).view(-1, 2, N, C)  # [P, 2, N, C]
        u, v = uv_pxnc[:, 0], uv_pxnc[:, 1]  # [P, N, C]
        if self.same_image_size:  # scalar bounds: much faster than broadcast tensor compares
            W, H = self.image_wh
        else:
            W, H = self.image_size[:, 0], self.image_size[:, 1]
        valid = ((u >= -0.5) & (u <= W - 0.5) & (v >= -0.5) & (v <= H - 0.5)).permute(1, 2, 0)  # [N, C, P]
        uv = uv_pxnc.permute(2, 3, 0, 1)  # [N, C, P, 2] view
        normal = None
        if with_normals:
            d = (xy[..., 1::2, :] - xy[..., 0::2, :]) * f  # [N, C, lines, 2]
            n = torch.stack((-d[..., 1], d[..., 0]), dim=-1)
            n = n / torch.linalg.norm(n, dim=-1, keepdim=True).clamp(min=1e-9)
            normal = n[:, :, self.line_of_point]
        return EdgeSamples(uv, normal, valid, self.part_index)

    def part_axes(self, link_poses: torch.Tensor):
        """Projected axes of the parts, for region samples (Eq. 3).

        Returns:
            ``(a_uv [N, C, Pr, 2], b_uv [N, C, Pr, 2], half_width_px [N, C, Pr])``; the half
            width is the mean lateral radius over the mean depth of the two ends times the focal
            length (points behind the camera get a zero width).
        """
        R = link_poses[:, self.link_index, :3, :3]
        t = link_poses[:, self.link_index, :3, 3]
        rot = lambda v: (R * v[None, :, None, :]).sum(-1)  # noqa: E731
        ends = torch.stack((rot(self.a) + t, rot(self.b) + t), dim=-2)  # [N, Pr, 2, 3]
        Xc = ends[:, None] @ self.R_cam[None, :, None].transpose(-1, -2) + self.t_cam[None, :, None, None]
        z = Xc[..., 2:]
        xy = Xc[..., :2] / z.clamp(min=self.min_depth_mm)
        f = torch.stack((self.K[:, 0, 0], self.K[:, 1, 1]), -1)[None, :, None, None]
        uv = xy * f + self.K[:, :2, 2][None, :, None, None]  # [N, C, Pr, 2, 2] (no distortion: axes only)
        depth = z[..., 0].mean(-1)
        radius = 0.5 * (self.radii_a[:, 0] + self.radii_b[:, 0])
        half = torch.where(depth > self.min_depth_mm, radius * f[..., 0, 0] / depth.clamp(min=self.min_depth_mm), 0.0)
        return uv[..., 0, :], uv[..., 1, :], half
