"""The silhouette edge points of ``SilhouetteEdges``, emitted straight as ``grid_sample``'s grid.

The likelihood's fast path (``tracking.LikelihoodFactory.make``, default preset) needs the edge points
only to read the spread gradient map. ``EdgeGrid`` computes the same points as
``SilhouetteEdges.forward`` (same cones, same knots, same interpolation weights), but

- from the FK's particle-last frames ``[F, 3, 4, N]`` (``FusedFK.frames_particles_last``): every
  step before the point GEMM is an elementwise op over contiguous rows of N values;
- in ``grid_sample``'s normalised coordinates (align_corners=False): the pixel -> [-1, 1] map is
  folded into the intrinsics, so no pass over the points converts them;
- in ``grid_sample``'s layout ``[C, P_g, N, 2]`` (one batch entry per camera, a P_g x N
  "image" of points), written by one batched GEMM per *group* of parts. A part's points depend
  only on its own 2 x K knots, so instead of one dense ``[P, K * lines]`` weight matrix (96%
  zeros) the parts with the same number of lines and similar lengths share a
  ``[parts, rows, L K + 1]`` block GEMM, their shorter point lists padded to the group's longest
  with rows that pick a constant "far" knot outside the image (read 0, never counted). For the
  upper body: the waist (two contour lines and the hem), the torso, and the four arm parts
  (39-44 points a line, 4% padding): ~5x fewer GEMM flops than the dense matrix.

Lines with an end behind a camera are moved far outside the image as well. It computes no
gradients (in-place, fused ops); the reference path ``SilhouetteEdges`` + ``cues.sample_map`` is
the differentiable one. ``tests/body/test_edge_grid.py`` keeps the points equal to
``SilhouetteEdges``'.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from torchmocap.body.edges import CORNERS_PER_PART, SilhouetteEdges, _distort_xy
from torchmocap.body.kinematics import rotate_particles_last

__all__ = ["EdgeGrid", "GridPoints", "group_parts"]

FAR = -4.0
"""Grid x coordinate of points that must read 0 and count as invalid: 1.5 image widths left of
the image (a line is far as a whole, never interpolated with a real knot; small enough that
``grid_sample``'s pixel index cannot overflow)."""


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


def group_parts(counts: list[int], lines: list[int] | None = None, max_padding: float = 0.2) -> list[tuple[int, int]]:
    """Runs ``(start, stop)`` of consecutive parts with the same number of lines whose point
    counts are within ``max_padding`` (as a fraction) of the run's largest, so that padding them
    to it wastes little.

    >>> group_parts([140, 88, 78, 88, 78])
    [(0, 1), (1, 5)]
    >>> group_parts([88, 88, 88], lines=[3, 2, 2])
    [(0, 1), (1, 3)]
    """
    lines = lines or [2] * len(counts)
    runs, start = [], 0
    for i in range(1, len(counts) + 1):
        if i == len(counts) or lines[i] != lines[start] or \
                not (1 - max_padding) * max(counts[start:i + 1]) <= min(counts[start:i + 1]):
            runs.append((start, i))
            start = i
    return runs


class EdgeGrid(torch.nn.Module):
    """``frames [F, 3, 4, N]`` -> ``GridPoints``: the edge points as grids ``[C, P_g, N, 2]`` of
    normalised coordinates, one per group of parts (padding rows far outside).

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
        self.register_buffer("r1", radii[None, :, :, 0, None])  # [1, Pr, end, 1]
        self.register_buffer("r2", radii[None, :, :, 1, None])
        self.register_buffer("side_sign", torch.tensor([1.0, -1.0], device=edges.a.device)[:, None, None, None])
        self.register_buffer("centers", edges.centers[:, None, :, None])  # [C, 1, 3, 1]
        self.register_buffer("R_cam", edges.R_cam[:, None, :, :, None])  # [C, 1, 3, 3, 1]
        self.register_buffer("t_cam", edges.t_cam[:, None, :, None])  # [C, 1, 3, 1]
        self.register_buffer("knot_tau", edges.knot_tau[:, None, None])  # [K, 1, 1]
        # grid = x * (2 fx / W) + (2 cx + 1) / W - 1 (and y with fy, cy, H): pixels -> [-1, 1]
        K, size = edges.K, edges.image_size
        scale = torch.stack((2 * K[:, 0, 0] / size[:, 0], 2 * K[:, 1, 1] / size[:, 1]), -1)  # [C, 2]
        offset = torch.stack(((2 * K[:, 0, 2] + 1) / size[:, 0] - 1, (2 * K[:, 1, 2] + 1) / size[:, 1] - 1), -1)
        as_c = lambda v: v[:, None, None, None].contiguous()  # noqa: E731  [C] -> [C, 1, 1, 1]
        self.register_buffer("sx", as_c(scale[:, 0]))
        self.register_buffer("sy", as_c(scale[:, 1]))
        self.register_buffer("ox", as_c(offset[:, 0]))
        self.register_buffer("oy", as_c(offset[:, 1]))
        # distortion coefficients [8, C, 1, 1, 1] (k1 k2 p1 p2 k3 k4 k5 k6), per camera
        self.has_distortion = edges.has_distortion
        self.register_buffer("dist", edges.dist.T[:, :, None, None, None].contiguous())
        self.min_depth_mm = edges.min_depth_mm
        self.knots = K_ = edges.knots
        self.num_points = edges.num_points
        # The lines' corners (SilhouetteEdges.line_corners, corner = 6 part + (0 A+o, 1 A-o,
        # 2 B+o, 3 B-o, 4 R_A, 5 R_B)) in this module's corner layout: 4 part + 2 side + end for
        # the contour corners, then 4 Pr + j for the outer rim point of the j-th capped end.
        Pr, P6 = len(edges.part_names), CORNERS_PER_PART
        corners = edges.line_corners.cpu()
        capped = sorted({(int(c) // P6, int(c) % P6 - 4) for c in corners.reshape(-1) if int(c) % P6 >= 4})
        contour = [0, 2, 1, 3]
        local = [4 * (c // P6) + contour[c % P6] if c % P6 < 4 else 4 * Pr + capped.index((c // P6, c % P6 - 4))
                 for c in corners.reshape(-1).tolist()]
        device = edges.line_corners.device
        self.register_buffer("line_corners", torch.tensor(local, device=device))
        self.register_buffer("cap_end", torch.tensor([2 * p + e for p, e in capped], dtype=torch.long, device=device))
        self.register_buffer("cap_part", torch.tensor([p for p, _ in capped], dtype=torch.long, device=device))
        self.register_buffer("cap_sign", torch.tensor([1.0 - 2.0 * e for _, e in capped], device=device)[:, None])
        self.num_lines = corners.shape[0]
        # Per group of parts: weights [parts, rows, L K + 1] from the sampler's dense weights
        # (part p's rows: the points of its L lines; columns: those lines' knots, then the far
        # knot for padding rows), the GEMM's knot rows into [(lines + 1) K] (the last line: far),
        # and, for tests, the sampler's index of every row (-1: padding).
        line_part, points_of_line, dense = edges.line_part, edges.line_of_point.cpu(), edges.weights.cpu()
        totals = list(edges.points_per_part)  # points of each part, all its lines
        lines_of_part = [[ln for ln, p in enumerate(line_part) if p == part] for part in range(len(totals))]
        self.groups = group_parts(totals, [len(ls) for ls in lines_of_part])
        self.group_point_index = []
        far_row = self.num_lines * K_
        for g, (lo, hi) in enumerate(self.groups):
            L, rows = len(lines_of_part[lo]), max(totals[lo:hi])
            w = torch.zeros(hi - lo, rows, L * K_ + 1)
            index = torch.full((hi - lo, rows), -1, dtype=torch.long)
            knot_rows = []
            for j, part in enumerate(range(lo, hi)):  # construction only
                row = 0
                for t, line in enumerate(lines_of_part[part]):
                    pts = torch.nonzero(points_of_line == line)[:, 0]
                    w[j, row:row + len(pts), t * K_:(t + 1) * K_] = dense[K_ * line:K_ * (line + 1), pts].T
                    index[j, row:row + len(pts)] = pts
                    row += len(pts)
                    knot_rows += list(range(K_ * line, K_ * (line + 1)))
                w[j, row:, L * K_] = 1.0
                knot_rows.append(far_row)
            self.register_buffer(f"group_weights_{g}", w.to(edges.weights.device))
            self.register_buffer(f"group_knots_{g}", torch.tensor(knot_rows, device=edges.weights.device))
            self.group_point_index.append(index.reshape(-1))

    def _distort_to_grid(self, x: torch.Tensor, y: torch.Tensor, out: torch.Tensor) -> None:
        """Normalised undistorted ``x, y [C, lines, K, N]`` -> grid coordinates written into
        ``out [C, lines, K, N, 2]`` (OpenCV's model, the reference sampler's ``_distort_xy``)."""
        if self.has_distortion:
            x, y = _distort_xy(x, y, self.dist)
        torch.addcmul(self.ox, x, self.sx, out=out[..., 0])
        torch.addcmul(self.oy, y, self.sy, out=out[..., 1])

    def forward(self, frames: torch.Tensor) -> GridPoints:
        """``frames [F, 3, 4, N]`` (T_world_frame, particle axis last) -> ``GridPoints``."""
        if torch.is_grad_enabled() and frames.requires_grad:
            raise ValueError("EdgeGrid is the tracker's no-gradient fast path (it writes in place); "
                             "for gradients use SilhouetteEdges (BodyModel.edge_sampler) and cues.sample_map")
        T = frames[self.primitive_frames]  # [Pr, 3, 4, N]
        N = T.shape[-1]
        rotated = rotate_particles_last(T[:, :, :3], self.vectors)  # [Pr, 4, 3, N]: R a, R b, e1, e2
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
        # corners [C, 4 Pr, 3, N]: A + oa, B + ob (side 0), A - oa, B - ob (side 1) per part
        X = torch.addcmul(ends[None, :, None], self.side_sign, offset[:, :, None]).flatten(1, 3)
        C, Pr = X.shape[0], ends.shape[0]
        if self.cap_end.numel():
            # the capped ends' outer rim points, as SilhouetteEdges.contour_endpoints: a quarter
            # turn on from the contour point, (-r1 sin t, r2 cos t), on the near side for A and
            # the far side for B when the camera is on B's side of that end's rim plane
            pick = lambda t: t.flatten(1, 2)[:, self.cap_end]  # noqa: E731  [C, Pr, end, N] -> [C, caps, N]
            r1, r2 = self.r1.flatten(1, 2)[:, self.cap_end], self.r2.flatten(1, 2)[:, self.cap_end]
            n_c = pick(norm)
            b1, b2 = (r1 * n_c).mul_(pick(sin_t)).neg_(), (r2 * n_c).mul_(pick(cos_t))
            end_points = ends.flatten(0, 1)[self.cap_end]  # [caps, 3, N]
            u = (ends[:, 1] - ends[:, 0])[self.cap_part]  # [caps, 3, N]
            flip = ((self.centers - end_points[None]) * u).sum(2).sign_().mul_(self.cap_sign)  # [C, caps, N]
            e1c, e2c = e1[self.cap_part, 0], e2[self.cap_part, 0]  # [caps, 3, N]
            rim = end_points + (b1 * flip)[:, :, None] * e1c + (b2 * flip)[:, :, None] * e2c  # [C, caps, 3, N]
            X = torch.cat((X, rim), 1)
        Xc = (self.R_cam * X[:, :, None]).sum(3) + self.t_cam  # [C, corners, 3, N]
        z = Xc[:, :, 2:]
        xy = Xc[:, :, :2] / z.clamp(min=self.min_depth_mm)  # [C, corners, 2, N]
        lines = self.num_lines
        xy = xy.index_select(1, self.line_corners).view(C, lines, 2, 2, N)  # [C, line, end, xy, N]
        behind = (z[:, :, 0] <= self.min_depth_mm).index_select(1, self.line_corners).view(C, lines, 2, N).any(2)
        knots = torch.lerp(xy[:, :, :1], xy[:, :, 1:], self.knot_tau)  # [C, lines, K, 2, N]
        K = self.knots
        # the GEMMs' knots, [C, lines + 1, K, N, 2]; the last line is the far knot of padding rows
        knots_grid = knots.new_empty(C, lines + 1, K, N, 2)
        knots_grid[:, lines, :, :, 0] = FAR
        knots_grid[:, lines, :, :, 1] = 0.0
        real = knots_grid[:, :lines]
        self._distort_to_grid(knots[:, :, :, 0], knots[:, :, :, 1], real)
        real[..., 0].masked_fill_(behind[:, :, None], FAR)
        flat = knots_grid.view(C, (lines + 1) * K, 2 * N)
        grids = []
        for g in range(len(self.groups)):  # a loop over the (two) groups of parts
            w = getattr(self, f"group_weights_{g}")  # [parts, rows, L K + 1]
            rows = flat.index_select(1, getattr(self, f"group_knots_{g}")).view(C, w.shape[0], w.shape[2], 2 * N)
            grids.append((w @ rows).view(C, -1, N, 2))  # [C, parts * rows, N, 2]
        # a margin of 1e-5 (~1e-3 px) for the GEMM's rounding
        inside = real.abs().amax() <= 1.0 - 1e-5
        return GridPoints(grids, inside, self.num_points)
