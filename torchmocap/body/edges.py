"""Silhouette edges of the body's cone primitives in each camera (DESIGN.md §4).

For an elliptic truncated cone from A to B with cross-section axes e1 (lateral) and e2 (depth)
and radii (r1, r2), the contour generator seen from camera centre O is where the surface
normal is perpendicular to the view vector w = O - M (M the axis midpoint). On the ellipse
p(t) = r1 cos t e1 + r2 sin t e2 the normal is ∝ (cos t / r1) e1 + (sin t / r2) e2, so
(cos t, sin t) ∝ ±(w·e2 / r2, -w·e1 / r1). For round cones this is DESIGN's
n = normalise((B - A) x (M - O)). The two contour lines A ± offset_A -> B ± offset_B are
sampled in *undistorted normalised* coordinates (where a 3D line stays a line) by one matrix
product with a fixed weight matrix, then distorted and mapped to pixels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from ..camera import StereoRig, distort_normalized
from .skeleton import Primitive
from .subject import SubjectMeasurements

__all__ = ["EdgeSamples", "SilhouetteEdges"]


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
        # 10% headroom: a contour line is a little longer than the axis when the cone tapers or tilts
        lengths = 1.1 * torch.linalg.norm(b - a, dim=-1)
        counts = [max(2, math.ceil(float(length) * focal / min_distance_mm / spacing_px) + 1) for length in lengths]
        # Two contour lines per part; line l = 2 * part + side. Weight matrix maps the stacked
        # end points [start of line 0, end of line 0, start of line 1, ...] to sample points.
        cols, line_of_point, part_of_point = [], [], []
        num_lines = 2 * len(primitives)
        for part, n in enumerate(counts):
            tau = torch.linspace(0.0, 1.0, n)
            for side in range(2):
                line = 2 * part + side
                w = torch.zeros(2 * num_lines, n)
                w[2 * line] = 1 - tau
                w[2 * line + 1] = tau
                cols.append(w)
                line_of_point += [line] * n
                part_of_point += [part] * n
        self.register_buffer("weights", torch.cat(cols, dim=1))  # [2 * lines, P]
        self.register_buffer("line_of_point", torch.tensor(line_of_point))
        self.register_buffer("part_index", torch.tensor(part_of_point))
        self.points_per_part = counts
        self.num_points = int(self.weights.shape[1])

        cams = rig.cameras
        self.register_buffer("R_cam", torch.stack([c.R_cam_world for c in cams]).float())  # [C, 3, 3]
        self.register_buffer("t_cam", torch.stack([c.t_cam_world_mm for c in cams]).float())  # [C, 3]
        self.register_buffer("centers", torch.stack([c.center_world_mm for c in cams]).float())
        self.register_buffer("K", torch.stack([c.K for c in cams]).float())
        self.register_buffer("dist", torch.stack([c.dist for c in cams]).float())
        self.has_distortion = bool((self.dist != 0).any())
        self.register_buffer("image_size", torch.tensor([[c.width, c.height] for c in cams], dtype=torch.float32))
        self.same_image_size = len({(c.width, c.height) for c in cams}) == 1
        self.image_wh = (float(cams[0].width), float(cams[0].height))
        self.min_depth_mm = 10.0

    def contour_endpoints(self, link_poses: torch.Tensor) -> torch.Tensor:
        """``link_poses [N, L, 4, 4]`` -> contour end points in world ``[N, C, lines, 2, 3]``."""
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

        def offset(radii):  # [Pr, 2] -> [N, C, Pr, 3]
            r1, r2 = radii[:, 0], radii[:, 1]
            cs = torch.stack((w2 / r2, -w1 / r1), dim=-1)
            cs = cs / torch.linalg.norm(cs, dim=-1, keepdim=True).clamp(min=1e-12)
            return (r1 * cs[..., 0])[..., None] * e1[:, None] + (r2 * cs[..., 1])[..., None] * e2[:, None]

        oa, ob = offset(self.radii_a), offset(self.radii_b)
        A, B = A[:, None], B[:, None]
        # lines: (A + oa -> B + ob), (A - oa -> B - ob) for every part
        ends = torch.stack((torch.stack((A + oa, B + ob), dim=-2), torch.stack((A - oa, B - ob), dim=-2)), dim=-3)
        N, C = ends.shape[:2]
        return ends.reshape(N, C, -1, 2, 3)

    def forward(self, link_poses: torch.Tensor, with_normals: bool = False) -> EdgeSamples:
        """``link_poses [N, L, 4, 4]`` (T_world_link) -> ``EdgeSamples`` with P = ``num_points``.

        Image normals are computed only when ``with_normals`` (the Eq. 1 search needs them).
        """
        ends = self.contour_endpoints(link_poses)  # [N, C, lines, 2, 3]
        N, C = ends.shape[:2]
        flat = ends.reshape(N, C, -1, 3)  # [N, C, 2 * lines, 3]: start, end of each line
        Xc = flat @ self.R_cam.transpose(-1, -2) + self.t_cam[:, None]
        z = Xc[..., 2:]
        xy = Xc[..., :2] / z.clamp(min=self.min_depth_mm)
        # A line with an end behind the camera is moved far outside the image, so the one
        # inside-the-image test below also masks it (no per-point gather of a depth mask).
        behind = (z <= self.min_depth_mm).reshape(N, C, -1, 2).any(-1, keepdim=True)  # [N, C, lines, 1]
        behind = behind.repeat_interleave(2, dim=2)  # per end point
        xy = torch.where(behind, torch.full_like(xy, 1e6), xy)
        f = torch.stack((self.K[:, 0, 0], self.K[:, 1, 1]), -1)[None, :, None]  # [1, C, 1, 2]
        c = self.K[:, :2, 2][None, :, None]
        # [N, C, 2(xy), 2 * lines] @ [2 * lines, P]: one GEMM over all particles and cameras
        if self.has_distortion:  # lines are lines in undistorted normalised coordinates
            ends = xy.permute(2, 3, 0, 1).reshape(self.weights.shape[0], -1)  # [2*lines, 2*N*C]
            pts = (self.weights.T @ ends).view(-1, 2, N, C).permute(2, 3, 0, 1)  # [N, C, P, 2]
            pts = torch.stack([distort_normalized(pts[:, k], self.dist[k]) for k in range(C)], dim=1)
            uv_pxnc = (pts * f + c).permute(2, 3, 0, 1)  # [P, 2, N, C]
        else:  # the pixel map is affine and the weights sum to 1: map the end points first
            ends = (xy * f + c).permute(2, 3, 0, 1).reshape(self.weights.shape[0], -1)  # [2*lines, 2*N*C]
            # one GEMM [P, 2*lines] @ [2*lines, 2*N*C]; this orientation ran 4x faster than
            # [N*C*2, 2*lines] @ [2*lines, P] with MKL, and leaves u and v contiguous
            uv_pxnc = (self.weights.T @ ends).view(-1, 2, N, C)  # [P, 2, N, C]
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
