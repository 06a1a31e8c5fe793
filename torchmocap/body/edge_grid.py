"""The silhouette edge points of ``SilhouetteEdges``, emitted straight as ``grid_sample``'s grid.

The likelihood's fast path (``Tracker.make_log_likelihood``, paper preset) needs the edge points
only to read the spread gradient map. ``EdgeGrid`` computes the same points as
``SilhouetteEdges.forward`` (same cones, same knots, same weights), but

- from the FK's particle-last frames ``[F, 3, 4, N]`` (``FusedFK.frames_particles_last``): every
  step before the point GEMM is an elementwise op over contiguous rows of N values;
- in ``grid_sample``'s normalised coordinates (align_corners=False): the pixel -> [-1, 1] map is
  folded into the intrinsics, so no pass over the points converts them;
- in ``grid_sample``'s layout ``[C, P, N, 2]`` (one batch entry per camera, a P x N "image" of
  points), written once by one batched GEMM ``[P, K * lines] @ [C, K * lines, 2 N]``.

Lines with an end behind a camera are moved far outside the image, where they read 0 and are
not counted (see ``cues.edge_grid``). ``tests/body/test_edge_grid.py`` keeps the points equal to
``SilhouetteEdges``'.
"""

from __future__ import annotations

import torch

from .edges import SilhouetteEdges

__all__ = ["EdgeGrid"]


def _rotate(R: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """``R [Pr, 3, 3, N]`` times constant vectors ``v [Pr, V, 3]`` -> ``[Pr, V, 3, N]``."""
    R = R[:, None]  # [Pr, 1, 3, 3, N]
    v = v[:, :, None, :, None]  # [Pr, V, 1, 3, 1]
    return R[:, :, :, 0] * v[:, :, :, 0] + R[:, :, :, 1] * v[:, :, :, 1] + R[:, :, :, 2] * v[:, :, :, 2]


class EdgeGrid(torch.nn.Module):
    """``frames [F, 3, 4, N]`` -> edge points ``[C, P, N, 2]`` in normalised grid coordinates.

    Args:
        edges: the edge sampler whose points to emit (geometry, cameras, knots, weights).
        primitive_frames: ``[Pr]`` index into the FK's frames of each primitive's link.
    """

    def __init__(self, edges: SilhouetteEdges, primitive_frames: torch.Tensor):
        super().__init__()
        self.register_buffer("primitive_frames", primitive_frames.to(edges.a.device).long())
        # a, b, e1, e2 of every primitive, rotated together: [Pr, 4, 3]
        self.register_buffer("vectors", torch.stack((edges.a, edges.b, edges.e1, edges.e2), 1))
        self.register_buffer("radii_a", edges.radii_a[:, :, None])  # [Pr, 2, 1]
        self.register_buffer("radii_b", edges.radii_b[:, :, None])
        self.register_buffer("centers", edges.centers[:, None, :, None])  # [C, 1, 3, 1]
        self.register_buffer("R_cam", edges.R_cam[:, None, :, :, None])  # [C, 1, 3, 3, 1]
        self.register_buffer("t_cam", edges.t_cam[:, None, :, None])  # [C, 1, 3, 1]
        self.register_buffer("knot_tau", edges.knot_tau[:, None])  # [K, 1]
        self.register_buffer("dist", edges.dist.T[:, :, None, None, None].contiguous())  # [8, C, 1, 1, 1]
        # grid = x * (2 fx / W) + (2 cx + 1) / W - 1 (and y with fy, cy, H): pixels -> [-1, 1]
        K, size = edges.K, edges.image_size
        scale = torch.stack((2 * K[:, 0, 0] / size[:, 0], 2 * K[:, 1, 1] / size[:, 1]), -1)  # [C, 2]
        offset = torch.stack(((2 * K[:, 0, 2] + 1) / size[:, 0] - 1, (2 * K[:, 1, 2] + 1) / size[:, 1] - 1), -1)
        self.register_buffer("grid_scale", scale[:, :, None, None, None])  # [C, 2, 1, 1, 1]
        self.register_buffer("grid_offset", offset[:, :, None, None, None])
        self.register_buffer("weights_T", edges.weights.T.contiguous())  # [P, K * lines]
        self.has_distortion = edges.has_distortion
        self.min_depth_mm = edges.min_depth_mm
        self.knots = edges.knots
        self.num_points = edges.num_points
        self.image_size = [(int(w), int(h)) for w, h in edges.image_size.tolist()]

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        """``frames [F, 3, 4, N]`` (T_world_frame, particle axis last) -> ``[C, P, N, 2]``."""
        T = frames[self.primitive_frames]  # [Pr, 3, 4, N]
        N = T.shape[-1]
        rotated = _rotate(T[:, :, :3], self.vectors)  # [Pr, 4, 3, N]
        t = T[:, None, :, 3]
        A, B = rotated[:, 0] + t[:, 0], rotated[:, 1] + t[:, 0]  # [Pr, 3, N]
        e1, e2 = rotated[:, 2], rotated[:, 3]
        # contour generator directions, as SilhouetteEdges.contour_endpoints
        w = self.centers - 0.5 * (A + B)  # [C, Pr, 3, N]
        w1, w2 = (w * e1).sum(2), (w * e2).sum(2)  # [C, Pr, N]

        def offset(radii):  # [Pr, 2, 1] -> [C, Pr, 3, N]; (cos t, sin t) ∝ (w2 / r2, -w1 / r1)
            r1, r2 = radii[:, 0], radii[:, 1]
            cos_t, sin_t = w2 / r2, -w1 / r1
            norm = torch.rsqrt((cos_t * cos_t + sin_t * sin_t).clamp(min=1e-24))
            return (r1 * cos_t * norm)[:, :, None] * e1 + (r2 * sin_t * norm)[:, :, None] * e2

        oa, ob = offset(self.radii_a), offset(self.radii_b)
        # line ends [C, Pr, side, end, 3, N]: (A + oa -> B + ob), (A - oa -> B - ob)
        ends = torch.stack((torch.stack((A + oa, B + ob), 2), torch.stack((A - oa, B - ob), 2)), 2)
        C, Pr = ends.shape[:2]
        X = ends.reshape(C, Pr * 4, 1, 3, N)
        Xc = (self.R_cam * X).sum(3) + self.t_cam  # [C, 4 Pr, 3, N]
        z = Xc[:, :, 2]
        xy = Xc[:, :, :2] / z.clamp(min=self.min_depth_mm)[:, :, None]  # [C, 4 Pr, 2, N]
        lines = 2 * Pr
        behind = (z <= self.min_depth_mm).view(C, lines, 2, N).any(2)  # [C, lines, N]
        xy = xy.view(C, lines, 2, 2, N)  # [C, line, end, xy, N]
        tau = self.knot_tau[:, :, None]  # [K, 1, 1]
        knots = xy[:, :, :1] * (1 - tau) + xy[:, :, 1:] * tau  # [C, lines, K, 2, N]
        x, y = knots[:, :, :, 0], knots[:, :, :, 1]  # [C, lines, K, N]
        if self.has_distortion:
            k1, k2, p1, p2, k3, k4, k5, k6 = self.dist
            xx, yy, xy2 = x * x, y * y, 2 * x * y
            r2 = xx + yy
            radial = (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
            x, y = x * radial + p1 * xy2 + p2 * (r2 + 2 * xx), y * radial + p1 * (r2 + 2 * yy) + p2 * xy2
        gx = x * self.grid_scale[:, 0] + self.grid_offset[:, 0]
        gy = y * self.grid_scale[:, 1] + self.grid_offset[:, 1]
        gx = torch.where(behind[:, :, None], -1e6, gx)
        knots_grid = torch.stack((gx, gy), -1).view(C, lines * self.knots, 2 * N)  # [C, K * lines, (N, xy)]
        return (self.weights_T @ knots_grid).view(C, -1, N, 2)
