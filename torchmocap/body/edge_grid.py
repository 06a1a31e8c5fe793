"""The silhouette edge points of ``SilhouetteEdges``, emitted straight as ``grid_sample``'s grid.

The likelihood's fast path (``Tracker.make_log_likelihood``, paper preset) needs the edge points
only to read the spread gradient map. ``EdgeGrid`` computes the same points as
``SilhouetteEdges.forward`` (same cones, same knots, same interpolation weights), but

- from the FK's particle-last frames ``[F, 3, 4, N]`` (``FusedFK.frames_particles_last``): every
  step before the point GEMM is an elementwise op over contiguous rows of N values;
- in ``grid_sample``'s normalised coordinates (align_corners=False): the pixel -> [-1, 1] map is
  folded into the intrinsics, so no pass over the points converts them;
- in ``grid_sample``'s layout ``[C, P_g, N, 2]`` (one batch entry per camera, a P_g x N
  "image" of points), written by one batched GEMM per *group* of parts. A part's points depend
  only on its own 2 x K knots, so instead of one dense ``[P, K * lines]`` weight matrix (96%
  zeros) the parts of similar length share a ``[parts, rows, 2 K + 1]`` block GEMM, their
  shorter lines padded to the group's longest with rows that pick a constant "far" knot
  outside the image (read 0, never counted). For the upper body: the torso, and the four arm
  parts (39-44 points a line, 4% padding): ~5x fewer GEMM flops than the dense matrix.

Lines with an end behind a camera are moved far outside the image as well. It computes no
gradients (in-place, fused ops); the reference path ``SilhouetteEdges`` + ``cues.sample_map`` is
the differentiable one. ``tests/body/test_edge_grid.py`` keeps the points equal to
``SilhouetteEdges``'.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from .edges import SilhouetteEdges

__all__ = ["EdgeGrid", "GridPoints", "group_parts"]

FAR = -1e6
"""Grid x coordinate of points that must read 0 and count as invalid (far outside the image)."""


@dataclass(frozen=True)
class GridPoints:
    """The edge points of N configurations as ``grid_sample`` grids, one per group of parts.

    Attributes:
        grids: ``[C, P_g, N, 2]`` normalised coordinates (align_corners=False) per group; padding
            rows sit at x = ``FAR``.
        inside: 0-d bool, True when every knot of every line lies inside the image in every
            camera (then so does every point: points are convex combinations of neighbouring
            knots, and the image is convex).
        num_points: P, the real (unpadded) points per camera over all groups.
    """

    grids: list[torch.Tensor]
    inside: torch.Tensor
    num_points: int


def group_parts(counts: list[int], max_padding: float = 0.2) -> list[tuple[int, int]]:
    """Runs ``(start, stop)`` of consecutive parts whose point counts are within ``max_padding``
    (as a fraction) of the run's largest, so that padding them to it wastes little.

    >>> group_parts([70, 44, 39, 44, 39])
    [(0, 1), (1, 5)]
    """
    runs, start = [], 0
    for i in range(1, len(counts) + 1):
        if i == len(counts) or not (1 - max_padding) * max(counts[start:i + 1]) <= min(counts[start:i + 1]):
            runs.append((start, i))
            start = i
    return runs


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
        radii = torch.stack((edges.radii_a, edges.radii_b), 1)  # [Pr, end, (r1, r2)]
        self.register_buffer("r1", radii[None, :, :, 0, None])  # [1, Pr, 2, 1]
        self.register_buffer("r2", radii[None, :, :, 1, None])
        self.register_buffer("side_sign", torch.tensor([1.0, -1.0])[:, None, None, None])  # [side, 1, 1, 1]
        self.register_buffer("centers", edges.centers[:, None, :, None])  # [C, 1, 3, 1]
        self.register_buffer("R_cam", edges.R_cam[:, None, :, :, None])  # [C, 1, 3, 3, 1]
        self.register_buffer("t_cam", edges.t_cam[:, None, :, None])  # [C, 1, 3, 1]
        self.register_buffer("knot_tau", edges.knot_tau[:, None, None])  # [K, 1, 1]
        # grid = x * (2 fx / W) + (2 cx + 1) / W - 1 (and y with fy, cy, H): pixels -> [-1, 1]
        K, size = edges.K, edges.image_size
        scale = torch.stack((2 * K[:, 0, 0] / size[:, 0], 2 * K[:, 1, 1] / size[:, 1]), -1)  # [C, 2]
        offset = torch.stack(((2 * K[:, 0, 2] + 1) / size[:, 0] - 1, (2 * K[:, 1, 2] + 1) / size[:, 1] - 1), -1)
        as_c = lambda v: v[:, None, None, None, None].contiguous()  # noqa: E731  [C] -> [C, 1, 1, 1, 1]
        self.register_buffer("sx", as_c(scale[:, 0]))
        self.register_buffer("sy", as_c(scale[:, 1]))
        self.register_buffer("ox", as_c(offset[:, 0]))
        self.register_buffer("oy", as_c(offset[:, 1]))
        # distortion coefficients per camera, the tangential ones pre-scaled by the grid scale
        # (gx = sx (x radial + 2 p1 x y + p2 (r2 + 2 x^2)) + ox); the rational denominator and
        # k3 only when some camera has them (most calibrations: k1 k2 p1 p2 only)
        d = edges.dist  # [C, 8]: k1 k2 p1 p2 k3 k4 k5 k6
        self.has_distortion = edges.has_distortion
        self.has_k3 = bool((d[:, 4] != 0).any())
        self.has_rational = bool((d[:, 5:] != 0).any())
        for i, name in enumerate(("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6")):
            self.register_buffer(name, as_c(d[:, i]))
        self.min_depth_mm = edges.min_depth_mm
        self.knots = K_ = edges.knots
        self.num_points = edges.num_points
        # Per group of parts: weights [parts, 2 n_max, 2 K + 1] taken from the sampler's dense
        # weights (part p's rows: its two lines' knots; columns: its 2 n_p points), padding rows
        # on the far knot (index 2 K); and, for tests, the sampler's index of every row (-1: pad).
        counts = edges.points_per_part
        first = [2 * sum(counts[:p]) for p in range(len(counts))]  # first point of each part (2 lines)
        self.groups = group_parts(counts)
        self.group_point_index = []
        for g, (lo, hi) in enumerate(self.groups):
            n_max = max(counts[lo:hi])
            w = torch.zeros(hi - lo, 2 * n_max, 2 * K_ + 1)
            index = torch.full((hi - lo, 2 * n_max), -1, dtype=torch.long)
            for j, p in enumerate(range(lo, hi)):  # construction only
                n = counts[p]
                block = edges.weights[2 * K_ * p:2 * K_ * (p + 1), first[p]:first[p] + 2 * n].T  # [2 n, 2 K]
                for side in range(2):
                    rows = slice(side * n_max, side * n_max + n)
                    w[j, rows, :2 * K_] = block[side * n:(side + 1) * n]
                    w[j, side * n_max + n:(side + 1) * n_max, 2 * K_] = 1.0
                    index[j, rows] = torch.arange(first[p] + side * n, first[p] + (side + 1) * n)
            self.register_buffer(f"group_weights_{g}", w.to(edges.weights.device))
            self.group_point_index.append(index.reshape(-1))

    def _distort_to_grid(self, x: torch.Tensor, y: torch.Tensor, out: torch.Tensor) -> None:
        """Normalised undistorted ``x, y [C, Pr, side, K, N]`` -> grid coordinates written into
        ``out [C, Pr, side, K, N, 2]`` (OpenCV's model, as ``camera.distort_normalized``)."""
        if not self.has_distortion:
            torch.addcmul(self.ox, x, self.sx, out=out[..., 0])
            torch.addcmul(self.oy, y, self.sy, out=out[..., 1])
            return
        xx, yy, xy = x * x, y * y, x * y
        r2 = xx + yy
        poly = self.k3 * r2 + self.k2 if self.has_k3 else self.k2.expand_as(r2)
        radial = torch.addcmul(self.k1, r2, poly).mul_(r2).add_(1.0)  # 1 + k1 r2 + k2 r2^2 (+ k3 r2^3)
        if self.has_rational:
            denom = torch.addcmul(self.k5, r2, self.k6).mul_(r2).add_(self.k4).mul_(r2).add_(1.0)
            radial = radial.div_(denom)
        # x radial + 2 p1 x y + p2 (r2 + 2 x^2), then the grid map
        xd = torch.addcmul(x * radial, xy, 2 * self.p1).addcmul_(r2 + 2 * xx, self.p2)
        yd = torch.addcmul(y * radial, xy, 2 * self.p2).addcmul_(r2 + 2 * yy, self.p1)
        torch.addcmul(self.ox, xd, self.sx, out=out[..., 0])
        torch.addcmul(self.oy, yd, self.sy, out=out[..., 1])

    def forward(self, frames: torch.Tensor) -> GridPoints:
        """``frames [F, 3, 4, N]`` (T_world_frame, particle axis last) -> ``GridPoints``."""
        if torch.is_grad_enabled() and frames.requires_grad:
            raise ValueError("EdgeGrid is the tracker's no-gradient fast path (it writes in place); "
                             "for gradients use SilhouetteEdges (BodyModel.edge_sampler) and cues.sample_map")
        T = frames[self.primitive_frames]  # [Pr, 3, 4, N]
        N = T.shape[-1]
        rotated = _rotate(T[:, :, :3], self.vectors)  # [Pr, 4, 3, N]: R a, R b, e1, e2
        ends = rotated[:, :2] + T[:, None, :, 3]  # [Pr, end, 3, N]: the axis ends A, B
        e1, e2 = rotated[:, 2:3], rotated[:, 3:4]  # [Pr, 1, 3, N]
        # contour generator directions, as SilhouetteEdges.contour_endpoints:
        # (cos t, sin t) ∝ (w.e2 / r2, -w.e1 / r1), w from the axis midpoint to the camera
        w = self.centers - 0.5 * (ends[:, 0] + ends[:, 1])  # [C, Pr, 3, N]
        w1, w2 = (w * e1[:, 0]).sum(2)[:, :, None], (w * e2[:, 0]).sum(2)[:, :, None]  # [C, Pr, 1, N]
        cos_t, sin_t = w2 / self.r2, w1 / -self.r1  # [C, Pr, end, N]
        norm = torch.rsqrt(torch.addcmul(sin_t * sin_t, cos_t, cos_t).clamp_(min=1e-24))
        a1, a2 = (self.r1 * norm).mul_(cos_t), (self.r2 * norm).mul_(sin_t)
        offset = a1[:, :, :, None] * e1 + a2[:, :, :, None] * e2  # [C, Pr, end, 3, N]
        # line ends [C, Pr, side, end, 3, N]: (A + oa -> B + ob), (A - oa -> B - ob)
        X = torch.addcmul(ends[None, :, None], self.side_sign, offset[:, :, None])
        C, Pr = X.shape[:2]
        lines = 2 * Pr
        Xc = (self.R_cam * X.view(C, 2 * lines, 1, 3, N)).sum(3) + self.t_cam  # [C, 2 lines, 3, N]
        z = Xc[:, :, 2:]
        xy = (Xc[:, :, :2] / z.clamp(min=self.min_depth_mm)).view(C, lines, 2, 2, N)  # [C, line, end, xy, N]
        knots = torch.lerp(xy[:, :, :1], xy[:, :, 1:], self.knot_tau)  # [C, lines, K, 2, N]
        K = self.knots
        # the GEMMs' input: per part its 2 K knots and the far knot, [C, Pr, 2 K + 1, N, 2]
        knots_grid = knots.new_empty(C, Pr, 2 * K + 1, N, 2)
        knots_grid[:, :, 2 * K, :, 0] = FAR
        knots_grid[:, :, 2 * K, :, 1] = 0.0
        real = knots_grid[:, :, :2 * K].view(C, Pr, 2, K, N, 2)
        knots = knots.view(C, Pr, 2, K, 2, N)
        self._distort_to_grid(knots[..., 0, :], knots[..., 1, :], real)
        behind = (z[:, :, 0] <= self.min_depth_mm).view(C, Pr, 2, 1, 2, N).any(4)  # [C, Pr, side, 1, N]
        real[..., 0].masked_fill_(behind, FAR)
        grids = []
        for g, (lo, hi) in enumerate(self.groups):  # a loop over the (two) groups of parts
            w = getattr(self, f"group_weights_{g}")  # [parts, rows, 2 K + 1]
            out = w @ knots_grid[:, lo:hi].reshape(C, hi - lo, 2 * K + 1, 2 * N)  # [C, parts, rows, 2 N]
            grids.append(out.view(C, -1, N, 2))
        # a margin of 1e-5 (~1e-3 px) for the GEMM's rounding
        inside = real.abs().amax() <= 1.0 - 1e-5
        return GridPoints(grids, inside, self.num_points)
