"""The tracker's fast likelihood path written for autograd: the refinement's per-step cost.

The tracker's fast path (``tracking.LikelihoodFactory.fast_stages``: fused FK particle last ->
``body.EdgeGrid``'s edge points straight as ``grid_sample`` grids -> Eq. 2 / Eq. 6 + Eq. 9 + the
tracker's priors) writes in place and computes no gradients; the reference path
(``cue_inputs`` + ``cues.Likelihood``) is differentiable, but one pose's forward and backward
there is ~2150 ATen calls, among them thin GEMMs (``[70, 1044] @ [1044, 4]``) that the CPU BLAS
runs on a slow path. ``GridLogLikelihood`` computes the fast path's numbers from the same
buffers (``FusedFK``'s local transforms, ``EdgeGrid``'s primitives, cameras, knots and
distortion) with no in-place writes, in ~1430 calls and none of those GEMMs:

- the FK keeps each tree level as its own tensor (a parent is a view of the level above, no
  scatter into a frame table) and composes a level in one broadcast product and sum;
- the corners, their projection and lens distortion run on ``[C, corners, N]`` rows;
- every camera's edge points interpolate two knots of their line (the two non-zeros of
  ``SilhouetteEdges.weights``' column: one gather, one weighted sum), laid out
  ``[F * C, P, B, 2]``, read by one bilinear
  ``grid_sample`` over all frames' maps ``[F * C, 1, H, W]`` (each frame's rows read its own maps)
  and one nearest read of a map of ones for the validity (no gradient);
- Eq. 2 / Eq. 6 are ``cues.log_p_edge_*_grid``, Eq. 9 the tracker's ``LikelihoodFactory.blob_term``
  (the hands either way where ``cues.hand_matching`` says so), the priors
  ``LikelihoodFactory.log_prior``.

``tests/refine/test_refine_cost.py`` keeps its values and gradients equal to the reference path in
float64. Used by ``FrameCost`` whenever the tracker's likelihood takes the fast path.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from torchmocap.body.edge_grid import FAR
from torchmocap.cues import EdgeSums, log_p_edge_sad_grid, log_p_edge_ssd_grid
from torchmocap.tracking.likelihood import LikelihoodFactory

__all__ = ["GridLogLikelihood"]


class _Constants:
    """The FK's and the edge grid's buffers in one dtype and device (built once per pair)."""

    def __init__(self, factory: LikelihoodFactory, dtype: torch.dtype, device: torch.device):
        fk, eg, sampler, model = factory.model.fused_fk, factory.edge_grid, factory.sampler, factory.model
        cast = lambda t: t.to(device=device, dtype=dtype if t.is_floating_point() else t.dtype)  # noqa: E731
        # FK: per moving frame the local 4 x 4 is const + sin q . sin_m + (1 - cos q) . cos_m + q . slide
        self.local = cast(torch.stack((fk.local_const, fk.local_sin, fk.local_cos, fk.local_slide)))  # [4, Fr-1, 4, 4, 1]
        self.select_dofs = torch.nn.functional.one_hot(fk.dof_col, factory.model.D).T.to(device, dtype)  # [D, Fr - 1]
        self.levels = []  # per level: (lo, hi, parent slice (a, b) in the level above, or index)
        starts = [0] + [lo for lo, _ in fk._level_bounds]
        for d, (lo, hi) in enumerate(fk._level_bounds):
            above = starts[d]
            par = [int(p) - above for p in fk.parent[lo:hi]]
            run = (par[0], par[0] + 1) if len(set(par)) == 1 else \
                (par[0], par[-1] + 1) if par == list(range(par[0], par[-1] + 1)) else None
            self.levels.append((lo, hi, run, None if run is not None else torch.tensor(par, device=device)))
        self.level_sizes = [hi - lo for lo, hi in fk._level_bounds]
        self.eye = torch.eye(3, 4, dtype=dtype, device=device)[None, :, :, None]  # the root frame
        # edge geometry (EdgeGrid's buffers; the dense knot weights of SilhouetteEdges)
        self.primitive_frames = eg.primitive_frames.to(device)
        self.vectors = cast(eg.vectors)[:, :, None, :, None]  # [Pr, 4, 1, 3, 1]: a, b, e1, e2
        self.r1, self.r2 = cast(eg.r1), cast(eg.r2)  # [1, Pr, end, 1]
        self.centers = cast(eg.centers)  # [C, 1, 3, 1]
        self.R_cam, self.t_cam = cast(eg.R_cam), cast(eg.t_cam)  # [C, 1, 3, 3, 1], [C, 1, 3, 1]
        self.knot_tau = cast(eg.knot_tau)  # [K, 1, 1]
        self.scale = cast(torch.stack((eg.sx, eg.sy), -1))  # [C, 1, 1, 1, 2]: undistorted -> grid
        self.offset = cast(torch.stack((eg.ox, eg.oy), -1))
        self.far = torch.tensor([FAR, 0.0], dtype=dtype, device=device)
        self.is_x = torch.tensor([True, False], device=device)
        self.dist = cast(eg.dist) if eg.has_distortion else None  # [8, C, 1, 1, 1]
        if self.dist is not None:  # which terms the rig has (exact zeros skipped: the same numbers)
            self.dist_coefs = self.dist.unbind(0)
            self.has_k3 = bool(eg.dist[4].any())
            self.rational = bool(eg.dist[5:].any())
        self.line_corners = eg.line_corners.to(device)
        self.cap_end, self.cap_part = eg.cap_end.to(device), eg.cap_part.to(device)
        self.cap_sign = cast(eg.cap_sign)
        self.r1_cap = self.r1.flatten(1, 2)[:, self.cap_end]  # [1, caps, 1]: the capped ends' radii
        self.r2_cap = self.r2.flatten(1, 2)[:, self.cap_end]
        # each point interpolates two neighbouring knots of its line (the dense weights' two
        # non-zeros per column): a gather and a weighted sum instead of a GEMM (whose thin
        # backward [LK, P] @ [P, 2 N] is a slow path of the CPU BLAS)
        w = sampler.weights.T  # [P, lines * K]
        pair = w.topk(2, dim=1)  # the two largest weights (one of them may be 0 at a line's end)
        self.knot_pairs = pair.indices.reshape(-1).to(device)  # [P * 2]
        self.knot_weights = cast(pair.values)[:, :, None]  # [P, 2, 1]
        self.blob_frames = fk.out_index[model.blob_link].to(device)
        self.blob_offset = cast(model.blob_offset)[:, None, :, None]  # [3 blobs, 1, 3, 1]


def _distort(x: torch.Tensor, y: torch.Tensor, k: _Constants):
    """``body.edges._distort_xy`` (OpenCV's model) without the terms whose coefficients are all
    zero on the rig (k3; the rational k4..k6): bit for bit the same numbers, fewer ATen calls."""
    k1, k2, p1, p2, k3, k4, k5, k6 = k.dist_coefs
    xx, yy, xy2 = x * x, y * y, 2 * x * y
    r2 = xx + yy
    radial = 1 + r2 * (k1 + r2 * ((k2 + r2 * k3) if k.has_k3 else k2))
    if k.rational:
        radial = radial / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
    return x * radial + p1 * xy2 + p2 * (r2 + 2 * xx), y * radial + p1 * (r2 + 2 * yy) + p2 * xy2


class GridLogLikelihood:
    """``(q [F, B, D], maps gradient [F, C, 1, H, W], blob positions [F, 3, 3], present [F, 3])
    -> log p(z | q) [F, B]``, differentiable in q: the tracker's fast path (module docstring).

    Args:
        factory: the tracker's ``LikelihoodFactory``; usable when ``factory.use_fast_path``.
    """

    def __init__(self, factory: LikelihoodFactory):
        if not factory.use_fast_path:
            raise ValueError("GridLogLikelihood needs the tracker's fast-path likelihood (Eq. 2/6 + Eq. 9, fused FK)")
        self.factory = factory
        terms = factory.likelihood.terms
        self.squares = "eq2" in terms
        self.use_edges, self.use_blobs = bool(terms & {"eq2", "eq6"}), "eq9" in terms
        self._constants: dict = {}
        self._ones: dict = {}

    def constants(self, dtype: torch.dtype, device: torch.device) -> _Constants:
        key = (dtype, device)
        if key not in self._constants:
            self._constants[key] = _Constants(self.factory, dtype, device)
        return self._constants[key]

    def ones(self, maps: torch.Tensor) -> torch.Tensor:
        """A map of ones shaped as ``maps`` (kept: the validity read of every call)."""
        key = (tuple(maps.shape), maps.dtype, maps.device)
        if key not in self._ones:
            self._ones = {key: torch.ones_like(maps)}
        return self._ones[key]

    def frames(self, k: _Constants, q: torch.Tensor) -> torch.Tensor:
        """``q [N, D]`` -> every FK frame ``[Fr, 3, 4, N]`` (``FusedFK.frames_particles_last``)."""
        qj = (q @ k.select_dofs).T  # [Fr - 1, N]: each frame's DOF (a one-hot GEMM: no index backward)
        s, c1 = torch.sin(qj), 1 - torch.cos(qj)
        coef = torch.stack((torch.ones_like(qj), s, c1, qj))[:, :, None, None]  # [4, Fr - 1, 1, 1, N]
        local = (coef * k.local).sum(0)[:, None]  # [Fr - 1, 1, 4, 4, N]
        levels = [k.eye.expand(1, 3, 4, q.shape[0])]
        # one split (one backward node) rather than a slice per level
        for (lo, hi, run, index), local_level in zip(k.levels, local.split(k.level_sizes)):
            above = levels[-1]
            par = above[run[0]:run[1]] if run is not None else above.index_select(0, index)  # [J or 1, 3, 4, N]
            levels.append((par[:, :, :, None] * local_level).sum(2))
        return torch.cat(levels)

    def edge_grid(self, k: _Constants, T: torch.Tensor):
        """Frames ``[Fr, 3, 4, N]`` -> (normalised grid points ``[C, P, N, 2]``, as ``EdgeGrid``)."""
        Tp = T.index_select(0, k.primitive_frames)  # [Pr, 3, 4, N] (index_select: a tenth of indexing's CPU overhead)
        rotated = (Tp[:, None, :, :3] * k.vectors).sum(3)  # [Pr, 4, 3, N]: R a, R b, e1, e2
        ends = rotated[:, :2] + Tp[:, None, :, 3]  # [Pr, end, 3, N]
        e1, e2 = rotated[:, 2:3], rotated[:, 3:4]  # [Pr, 1, 3, N]
        w = k.centers - 0.5 * (ends[:, 0] + ends[:, 1])  # [C, Pr, 3, N]
        w1, w2 = (w * e1[:, 0]).sum(2)[:, :, None], (w * e2[:, 0]).sum(2)[:, :, None]  # [C, Pr, 1, N]
        cos_t, sin_t = w2 / k.r2, -w1 / k.r1  # [C, Pr, end, N]
        norm = torch.rsqrt((sin_t * sin_t + cos_t * cos_t).clamp(min=1e-24))
        cn, sn = cos_t * norm, sin_t * norm
        offset = (k.r1 * cn)[:, :, :, None] * e1 + (k.r2 * sn)[:, :, :, None] * e2  # [C, Pr, end, 3, N]
        X = torch.stack((ends + offset, ends - offset), 2).flatten(1, 3)  # [C, 4 Pr, 3, N]
        if k.cap_end.numel():  # the capped ends' outer rim points (EdgeGrid.forward)
            pick = lambda t: t.flatten(1, 2).index_select(1, k.cap_end)  # noqa: E731  [C, Pr, end, N] -> [C, caps, N]
            r1, r2 = k.r1_cap, k.r2_cap
            end_points = ends.flatten(0, 1).index_select(0, k.cap_end)  # [caps, 3, N]
            with torch.no_grad():  # which half of the rim: piecewise constant
                u = (ends[:, 1] - ends[:, 0]).index_select(0, k.cap_part)
                flip = ((k.centers - end_points[None]) * u).sum(2).sign() * k.cap_sign  # [C, caps, N]
            b1, b2 = -r1 * pick(sn) * flip, r2 * pick(cn) * flip
            rim = end_points + b1[:, :, None] * e1[:, 0].index_select(0, k.cap_part) \
                + b2[:, :, None] * e2[:, 0].index_select(0, k.cap_part)
            X = torch.cat((X, rim), 1)
        Xc = (k.R_cam * X[:, :, None]).sum(3) + k.t_cam  # [C, corners, 3, N]
        z = Xc[:, :, 2]
        xy = Xc[:, :, :2] / z.clamp(min=self.factory.edge_grid.min_depth_mm)[:, :, None]  # [C, corners, 2, N]
        C, N = xy.shape[0], xy.shape[-1]
        lines = k.line_corners.shape[0] // 2
        xy = xy.index_select(1, k.line_corners).view(C, lines, 2, 2, N)  # [C, line, end, xy, N]
        with torch.no_grad():
            behind = (z.index_select(1, k.line_corners) <= self.factory.edge_grid.min_depth_mm).view(C, lines, 2, N).any(2)
        knots = torch.lerp(xy[:, :, :1], xy[:, :, 1:], k.knot_tau)  # [C, lines, K, 2, N]
        x, y = knots[:, :, :, 0], knots[:, :, :, 1]
        if k.dist is not None:  # OpenCV's model, EdgeGrid's (out of place: differentiable)
            x, y = _distort(x, y, k)
        grid = torch.stack((x, y), -1) * k.scale + k.offset  # [C, lines, K, N, 2]
        grid = torch.where(behind[:, :, None, :, None] & k.is_x, k.far, grid)  # x far outside, as EdgeGrid
        return grid.flatten(1, 2)  # [C, lines * K, N, 2] knots, line-major

    def knots(self, q: torch.Tensor):
        """``q [F, B, D]`` -> (every camera's line knots ``[F, C, LK, B * 2]`` (normalised grid
        units, xy last) or None, the face and hand model points ``[F, B, 3, 3]`` mm or None): FK,
        corners, projection, distortion."""
        Fn, B, D = q.shape
        k = self.constants(q.dtype, q.device)
        T = self.frames(k, q.reshape(Fn * B, D))
        knots = points = None
        if self.use_edges:
            knots = self.edge_grid(k, T)  # [C, LK, N, 2]
            knots = knots.view(knots.shape[0], -1, Fn, B * 2).permute(2, 0, 1, 3)  # [F, C, LK, 2 B]
        if self.use_blobs:
            Tb = T.index_select(0, k.blob_frames)  # [3, 3, 4, N]
            points = ((Tb[:, :, :3] * k.blob_offset).sum(2) + Tb[:, :, 3]).permute(2, 0, 1).reshape(Fn, B, 3, 3)
        return knots, points

    def points_of_knots(self, knots: torch.Tensor) -> torch.Tensor:
        """Knots ``[F, C, LK, B * 2]`` -> the edge points as grids ``[F * C, P, B, 2]``: each
        point between two knots of its line."""
        k = self.constants(knots.dtype, knots.device)
        Fn, C, _, B2 = knots.shape
        P = k.knot_weights.shape[0]
        pairs = knots.index_select(2, k.knot_pairs).view(Fn, C, P, 2, B2)
        return (pairs * k.knot_weights).sum(3).view(Fn * C, P, B2 // 2, 2)

    def geometry(self, q: torch.Tensor):
        """``q [F, B, D]`` -> (the edge points as grids ``[F * C, P, B, 2]`` or None, the face
        and hand model points ``[F, B, 3, 3]`` mm or None): FK, corners, projection, distortion."""
        knots, points = self.knots(q)
        return (None if knots is None else self.points_of_knots(knots)), points

    def score(self, q: torch.Tensor, grid, points, gradient: torch.Tensor, positions_mm: torch.Tensor,
              present: torch.Tensor) -> torch.Tensor:
        """log p(z | q) ``[F, B]`` of poses ``q [F, B, D]`` whose edge points are ``grid
        [F * C, P, B, 2]`` and model points ``points [F, B, 3, 3]`` (``geometry``): the edge map
        read bilinearly, Eq. 2 / Eq. 6, Eq. 9 and the tracker's priors."""
        Fn, B, D = q.shape
        cfg = self.factory.config.cues
        log_l = self.factory.log_prior(q.reshape(Fn * B, D)).view(Fn, B)
        if grid is not None:
            C = gradient.shape[1]
            maps = gradient.reshape(Fn * C, 1, *gradient.shape[-2:]).to(q.dtype)
            g = F.grid_sample(maps, grid, mode=cfg.sample_mode, padding_mode="zeros", align_corners=False)
            with torch.no_grad():
                valid = F.grid_sample(self.ones(maps), grid, mode="nearest", padding_mode="zeros", align_corners=False)
            g = (g * valid).view(Fn, C, -1, B)  # [F, C, P, B]
            as_cn = lambda t: t.permute(1, 0, 2).reshape(C, Fn * B)  # noqa: E731  [F, C, B] -> [C, N]
            sums = EdgeSums(as_cn(g.sum(2)), as_cn((g * g).sum(2)) if self.squares else None,
                            as_cn(valid.view(Fn, C, -1, B).sum(2)))
            edge = log_p_edge_ssd_grid if self.squares else log_p_edge_sad_grid
            log_l = log_l + edge(sums, cfg.sigma_g, cfg.per_camera).view(Fn, B)
        if points is not None:
            # Eq. 9 as the tracker takes it: the hands either way per row (cues.hand_matching)
            log_l = log_l + self.factory.blob_term(points, positions_mm[:, None].to(q.dtype), present[:, None])
        return log_l

    def __call__(self, q: torch.Tensor, gradient: torch.Tensor, positions_mm: torch.Tensor,
                 present: torch.Tensor) -> torch.Tensor:
        """``q [F, B, D]``, ``gradient [F, C, 1, H, W]``, ``positions_mm [F, 3, 3]``,
        ``present [F, 3]`` -> log p(z | q) ``[F, B]``."""
        return self.score(q, *self.geometry(q), gradient, positions_mm, present)
