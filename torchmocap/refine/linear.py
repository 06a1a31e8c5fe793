"""Per-frame refinement on the linearised geometry: one batched FK a frame instead of one a step.

On the exact cost every Adam step of ``frame.refine_poses`` is a forward and backward through
FK, the edge primitives, projection and distortion: ~1500 small ATen calls a step, nearly all of
it per-operation overhead at one pose. Here the geometry (the line knots that the edge points
interpolate, 70 a camera against ~1000 points, and the face and hand model points) is
linearised once around the starting poses by forward differences, the ``1 + D`` poses of each
start in one batched, autograd-free call of ``GridLogLikelihood.knots``:

    knots(q0 + z * noise_sigma) ~ knots(q0) + J z,      J[:, d] = (knots(q0 + h sigma_d e_d) - knots(q0)) / h

(``z`` in motion-noise units, ``h = refine.fd_sigmas``), and the Adam steps run on the
linearised cost, whose gradient is written out (~20 ATen calls a step that compute): the edge
points from the knots by a fixed ``[P, LK]`` interpolation matrix, the edge map read there by
bilinear ``grid_sample`` and differentiated by its own backward kernel
(``aten.grid_sampler_2d_backward``: the exact gradient of the bilinear read), with the start's
validity (which points fall inside the image) kept, like the Jacobian; Eq. 9 on the linear
model points, the prior towards the filter's estimate and the upright prior are one quadratic in
z; the soft limits and the shoulder-pair prior exact. At z = 0 the linearised cost is the exact
cost, and ``gradient`` is the derivative of ``value`` (``tests/refine/test_refine_cost.py``,
float64).

Each frame keeps the iterate (the start included) of lowest linearised cost, or with
``refine.rescore`` of lowest exact cost (every iterate scored in one more batched FK): either
way never above the start's exact cost on the cost it is picked by. No host synchronisation;
CPU and GPU; the dtype of ``q0``.

The q-only terms (``LikelihoodFactory.log_prior``'s upright and shoulder-pair priors,
``FrameCost.penalties``) are written out here too, for their gradient; a test keeps their sum
equal to ``FrameCost``'s. Knots behind a camera (``EdgeGrid``'s far marker) get no Jacobian.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from torchmocap.body.edge_grid import FAR
from torchmocap.cues.facing import HANDS_EXCHANGED, log_p_distance_both_ways
from torchmocap.refine.adam import AdamSteps
from torchmocap.refine.cost import FrameCost, FrameEvidence

__all__ = ["LinearisedCost", "refine_linearised"]

_MODES = {"bilinear": 0, "nearest": 1, "bicubic": 2}  # grid_sampler_2d's interpolation codes


class _Constants:
    """The linearisation's per-DOF weights and offsets in one dtype and device (once per cost)."""

    def __init__(self, cost: FrameCost, dtype: torch.dtype, device: torch.device):
        m, s = cost.model, cost.settings
        factory = cost.grid.factory
        t, cues = factory.config.tracker, factory.config.cues
        cast = lambda x: x.to(device=device, dtype=dtype)  # noqa: E731
        self.scale = cast(m.noise_sigma)  # [D]: rad or mm per unit of z
        D = self.scale.shape[0]
        self.fd_rows = torch.cat((self.scale.new_zeros(1, D), torch.diag(s.fd_sigmas * self.scale)))  # [1 + D, D]
        self.prior_w = 1.0 / (s.prior_scale * self.scale) ** 2  # [D]: the prior towards the estimate
        self.lean_w = self.scale.new_zeros(D)  # tracker.upright_sigma_rad on the root's lean and tilt
        if t.upright_sigma_rad > 0:
            self.lean_w[factory.lean_cols.to(device)] = 1.0 / t.upright_sigma_rad ** 2
        self.lower, self.upper = cast(m.lower), cast(m.upper)
        self.limit_w = 1.0 / cast(cost.limit_sigma) ** 2
        self.pair_cols = factory.shoulder_pair_cols.to(device) if t.shoulder_pair_limit_rad > 0 else None
        self.pair_limit, self.pair_w = t.shoulder_pair_limit_rad, 1.0 / t.shoulder_pair_sigma_rad ** 2
        self.depth_w = torch.tensor([1.0, 1.0, cues.blob_depth_weight], dtype=dtype, device=device)
        self.sigma_d2 = cues.sigma_d_mm ** 2
        self.edge_w = -0.5 / cues.sigma_g ** 2  # d (-log p_edge) / d (sum of the camera means)
        self.sample_mode, self.mode = cues.sample_mode, _MODES[cues.sample_mode]
        self.per_camera, self.squares = cues.per_camera, cost.grid.squares
        # the edge points from the line knots (GridLogLikelihood.points_of_knots) as a dense [P, LK]
        # matrix: two non-zeros a row; products with it are the BLAS's fast shapes, where a gather
        # and its scatter-add backward over the knot axis cost ~0.3 ms each at one pose
        g = cost.grid.constants(dtype, device)
        P = g.knot_weights.shape[0]
        rows = torch.arange(P, device=device).repeat_interleave(2)
        lk = cost.grid.factory.sampler.weights.shape[0]  # lines x knots (the dense weights are [LK, P])
        self.W = torch.zeros(P, lk, dtype=dtype, device=device).index_put_(
            (rows, g.knot_pairs), g.knot_weights.reshape(-1), accumulate=True)  # [P, LK]
        self.WT = self.W.T.contiguous()


class LinearisedCost:
    """The refinement cost of ``q0 + z * noise_sigma`` on the geometry linearised at ``q0``.

    Args:
        cost: the ``FrameCost``; its likelihood on the fast path (``cost.grid`` not None).
        q0: ``[F, B, D]`` the linearisation points (the starting poses).
        evidence: the F frames' maps and blobs.
        q_prior: ``[F, D]`` the filter's estimates (or None: no prior).

    Attributes:
        knots0, JT_knots: ``[F * B, 1, C * 2 * LK]`` the line knots at ``q0`` (normalised grid
            units, ordered camera, xy, knot; the edge points interpolate them,
            ``GridLogLikelihood.points_of_knots``) and ``[F * B, D, C * 2 * LK]`` their
            derivative per unit of z, transposed (None without the edge cue).
        A_dist, b_dist, c_dist: -Eq. 9 on the linear model points as ``1/2 z'Az + b'z + c``:
            ``[F * B, D, D]``, ``[F * B, D]``, ``[F * B]`` (None without the distance cue).
    """

    def __init__(self, cost: FrameCost, q0: torch.Tensor, evidence: FrameEvidence, q_prior: torch.Tensor | None):
        if cost.grid is None:
            raise ValueError("LinearisedCost needs the fast-path likelihood (FrameCost.grid)")
        key = ("linear", q0.dtype, q0.device)
        if key not in cost.cache:
            cost.cache[key] = _Constants(cost, q0.dtype, q0.device)
        self.k = k = cost.cache[key]
        Fn, B, D = q0.shape
        self.shape, self.q0, self.cost = (Fn, B, D), q0, cost
        self.q_prior = None if q_prior is None else q_prior[:, None]  # [F, 1, D]
        h = cost.settings.fd_sigmas
        rows = (q0[:, :, None] + k.fd_rows).reshape(Fn, B * (1 + D), D)
        with torch.no_grad():
            knots, points = cost.grid.knots(rows)  # [F, C, LK, B (1 + D) 2]
        self.knots0 = self.JT_knots = self.A_dist = None
        if knots is not None:
            C, LK = knots.shape[1:3]
            knots = knots.view(Fn, C, LK, B, 1 + D, 2)
            # the line knots are linearised (LK = 70 a camera, against ~1000 edge points: the points
            # follow from them by a fixed interpolation, points_of_knots, at every step)
            J = (knots[:, :, :, :, 1:] - knots[:, :, :, :, :1]) / h  # [F, C, LK, B, D, 2]
            behind = (knots[..., :1, :1] == FAR).any(4, keepdim=True)  # [F, C, LK, B, 1, 1]: behind a camera
            J = J.masked_fill(behind, 0.0)
            # stored transposed, [F * B, D, C * 2 * LK]: z' J' and g' J are the CPU BLAS's fast shapes
            # (J z with several z is a thin GEMM on its slow path)
            self.JT_knots = J.permute(0, 3, 4, 1, 5, 2).reshape(Fn * B, D, C * 2 * LK)  # camera, xy, knot
            self.knots0 = knots[:, :, :, :, 0].permute(0, 3, 1, 4, 2).reshape(Fn * B, 1, C * 2 * LK)
            self.dims = (Fn, C, LK, B)
            self.maps = evidence.maps.gradient.reshape(Fn * C, 1, *evidence.maps.gradient.shape[-2:]).to(q0.dtype)
            self.ones = cost.grid.ones(self.maps)
            # the validity (inside the image) and the valid points per camera, of the start: kept
            # through the steps, like the Jacobian (the exact cost reads them again: rescore)
            self.valid, count = self._valid_count(self._grid(torch.zeros_like(q0)[:, :, None]))
            self.inv_count = 1.0 / count.clamp(min=1)  # [F * C, 1, 1, B]
            self.d_g = self.valid * (k.edge_w * self.inv_count)  # d cost / d g at every valid point (Eq. 6)
            self.has_points = count > 0
        if points is not None:  # -Eq. 9 = 1/2 sum_i w_i |p_i - c_i|^2, p = p0 + Jp z: a quadratic in z
            points = points.view(Fn, B, 1 + D, 9)
            Jp = ((points[:, :, 1:] - points[:, :, :1]) / h).transpose(2, 3).reshape(Fn * B, 9, D)
            blobs, seen = self._blobs_as_fitted(points[:, :, 0].reshape(Fn, B, 3, 3), evidence)  # [F, B, 3, 3], [F, B, 3]
            present = seen.to(q0.dtype)
            count = present.sum(-1, keepdim=True).clamp(min=1)
            w = (present[..., None] * k.depth_w / (k.sigma_d2 * count[..., None])).reshape(Fn * B, 9, 1)
            r0 = (points[:, :, 0] - blobs.reshape(Fn, B, 9)).reshape(Fn * B, 9, 1)
            WJ = w * Jp  # [F * B, 9, D]
            self.A_dist = Jp.transpose(1, 2) @ WJ
            self.b_dist = (r0.transpose(1, 2) @ WJ)[:, 0]
            self.c_dist = 0.5 * (w * r0 * r0).sum((1, 2))
        # the gradient of the quadratic terms in z: the prior towards the estimate, the upright
        # prior (diagonal, in q) and -Eq. 9 on the linear points: A z + b
        w_q = k.lean_w + (k.prior_w if q_prior is not None else 0.0)  # [D]
        offset = q0 * w_q - (self.q_prior * k.prior_w if q_prior is not None else 0.0)  # [F, B, D]: d/dq at z = 0
        A = torch.diag(w_q * k.scale * k.scale).expand(Fn * B, D, D)
        self.A_quad = A + self.A_dist if self.A_dist is not None else A.contiguous()
        b = (offset * k.scale).reshape(Fn * B, 1, D)
        self.b_quad = b + self.b_dist[:, None] if self.A_dist is not None else b
        dev0 = q0 - self.q_prior if q_prior is not None else torch.zeros_like(q0)
        c = 0.5 * (dev0 * dev0 * k.prior_w + q0 * q0 * k.lean_w).sum(-1).reshape(Fn * B, 1)  # [F * B, 1]
        self.c_quad = c + self.c_dist[:, None] if self.A_dist is not None else c
        # the soft limits in z: beyond [z_lower, z_upper], a quadratic of weight limit_w * scale^2
        self.z_lower = ((k.lower - q0) / k.scale).reshape(Fn * B, 1, D)
        self.z_upper = ((k.upper - q0) / k.scale).reshape(Fn * B, 1, D)
        self.limit_w_z = k.limit_w * k.scale * k.scale  # [D]

    def q_of(self, z: torch.Tensor) -> torch.Tensor:
        """``z [F, B, K, D]`` -> the poses ``[F, B, K, D]``."""
        return self.q0[:, :, None] + z * self.k.scale

    def _pair_terms(self, q: torch.Tensor, with_gradient: bool):
        """The shoulder-pair prior (``tracker.shoulder_pair_limit_rad``: the smaller of each arm's
        flexion and abduction beyond the limit) on ``q [F, B, K, D]``: its cost ``[F, B, K]`` and,
        when asked, its derivative in q ``[F, B, K, D]``."""
        k = self.k
        both, which = q[..., k.pair_cols].min(-1)  # [F, B, K, 2 arms]
        over = (both - k.pair_limit).clamp(min=0)
        value = 0.5 * k.pair_w * (over * over).sum(-1)
        if not with_gradient:
            return value, None
        push = F.one_hot(which, 2).to(q.dtype) * (k.pair_w * over)[..., None]  # [F, B, K, 2, 2]
        return value, torch.zeros_like(q).index_add(-1, k.pair_cols.flatten(), push.flatten(-2))

    def _grid(self, z: torch.Tensor) -> torch.Tensor:
        """``z [F, B, K, D]`` -> the linearised edge points ``[F * C, P, B * K, 2]`` (a strided view)."""
        Fn, C, LK, B = self.dims
        K = z.shape[2]
        knots = torch.baddbmm(self.knots0, z.reshape(Fn * B, K, -1), self.JT_knots)  # [F * B, K, C * 2 * LK]
        knots = knots.view(Fn, B, K, C, 2, LK).permute(0, 3, 1, 2, 4, 5).reshape(Fn * C, B * K * 2, LK)
        points = knots @ self.k.WT  # [F * C, B K 2, P]
        return points.view(Fn * C, B * K, 2, -1).permute(0, 3, 1, 2)

    def _valid_count(self, grid: torch.Tensor):
        """Edge points ``[F * C, P, N, 2]`` -> validity ``[F * C, 1, P, N]`` and the valid points
        per camera (pooled over the cameras unless ``cues.per_camera``) ``[F * C, 1, 1, N]``."""
        valid = F.grid_sample(self.ones, grid, mode="nearest", padding_mode="zeros", align_corners=False)
        count = valid.sum(2, keepdim=True)
        if not self.k.per_camera:
            Fn, C = self.dims[:2]
            count = count.view(Fn, C, 1, 1, -1).sum(1, keepdim=True).expand(Fn, C, 1, 1, -1).reshape(count.shape)
        return valid, count

    def _blobs_as_fitted(self, points0: torch.Tensor, evidence: FrameEvidence) -> tuple[torch.Tensor, torch.Tensor]:
        """Each row's blobs ``[F, B, 3, 3]`` and their presence ``[F, B, 3]``, the two hands in the
        order that fits the row's start ``points0 [F, B, 3, 3]`` when the tracker takes them
        either way (``cues.hand_matching``; ``GridLogLikelihood``'s Eq. 9 takes the better of the
        two): the linearised Eq. 9 keeps the start's order through the steps."""
        Fn, B = points0.shape[:2]
        positions = evidence.positions_mm.to(points0.dtype)[:, None].expand(Fn, B, 3, 3)
        present = evidence.present[:, None].expand(Fn, B, 3)
        if not self.cost.likelihood.hands_either:  # as GridLogLikelihood's blob_term
            return positions, present
        cues = self.cost.likelihood.config.cues
        swap = HANDS_EXCHANGED
        given, other = log_p_distance_both_ways(points0, positions, present, cues.sigma_d_mm, cues.blob_depth_weight)
        exchange = other > given  # [F, B]: ties as given, as log_p_distance_either_hands' maximum
        return (torch.where(exchange[..., None, None], positions[..., swap, :], positions),
                torch.where(exchange[..., None], present[..., swap], present))

    @torch.no_grad()
    def value(self, z: torch.Tensor) -> torch.Tensor:
        """``z [F, B, K, D]`` (K iterates per start) -> the linearised cost ``[F, B, K]``."""
        Fn, B, D = self.shape
        K = z.shape[2]
        k = self.k
        q = self.q_of(z)
        over = q - q.clamp(k.lower, k.upper)  # beyond the limits
        value = 0.5 * (over * over * k.limit_w).sum(-1)
        zf = z.reshape(Fn * B, K, D)  # the quadratic terms: 1/2 z'Az + b'z + c
        quad = (torch.baddbmm(self.b_quad, zf, self.A_quad, alpha=0.5) * zf).sum(-1) + self.c_quad
        value = value + quad.view(Fn, B, K)
        if k.pair_cols is not None:
            value = value + self._pair_terms(q, False)[0]
        if self.knots0 is not None:
            C = self.dims[1]
            grid = self._grid(z)  # [F * C, P, B * K, 2]
            g = F.grid_sample(self.maps, grid, mode=k.sample_mode, padding_mode="zeros", align_corners=False)
            miss = (1 - g) * (1 - g) if k.squares else 1 - g  # Eq. 2 / Eq. 6 per valid point
            P = miss.shape[2]
            sums = (miss.view(Fn * C, 1, P, B, K) * self.valid[..., None]).sum(2)  # [F * C, 1, B, K]
            means = (sums * self.inv_count.view(Fn * C, 1, B, 1)).view(Fn, C, B, K)
            has = self.has_points.view(Fn, C, B, 1)
            if not k.per_camera:  # one pooled mean (the count is already pooled)
                means, has = means.sum(1, keepdim=True), has[:, :1]
            means = torch.where(has, means, 1.0)  # 1: a camera without a valid point
            value = value - k.edge_w * means.sum(1)
        return value

    @torch.no_grad()
    def gradient(self, z: torch.Tensor) -> torch.Tensor:
        """``z [F, B, D]`` -> d cost / d z ``[F, B, D]``, written out (~20 ATen calls that compute)."""
        Fn, B, D = self.shape
        k = self.k
        zf = z.view(Fn * B, 1, D)
        # the soft limits (z beyond [z_lower, z_upper]) and the quadratic terms (A z + b)
        grad = torch.addcmul(self.b_quad, zf - zf.clamp(self.z_lower, self.z_upper), self.limit_w_z)
        grad = torch.baddbmm(grad, zf, self.A_quad)  # [F * B, 1, D]
        if k.pair_cols is not None:
            grad = grad + (self._pair_terms(self.q0 + z * k.scale, True)[1] * k.scale).view(Fn * B, 1, D)
        if self.knots0 is not None:
            _, C, LK, _ = self.dims
            grid = self._grid(z[:, :, None])  # [F * C, P, B, 2]
            d_g = self.d_g
            if k.squares:  # Eq. 2: (1 - g)^2
                g = F.grid_sample(self.maps, grid, mode=k.sample_mode, padding_mode="zeros", align_corners=False)
                d_g = d_g * (2 - 2 * g)
            _, d_grid = torch.ops.aten.grid_sampler_2d_backward(d_g, self.maps, grid, k.mode, 0, False, [False, True])
            # back through the interpolation: d knots = d points W
            d_knots = d_grid.permute(0, 2, 3, 1).reshape(Fn * C, B * 2, -1) @ k.W  # [F * C, B 2, LK]
            d_knots = d_knots.view(Fn, C, B, 2, LK).permute(0, 2, 1, 3, 4).reshape(Fn * B, 1, C * 2 * LK)
            grad = torch.baddbmm(grad, d_knots, self.JT_knots.transpose(1, 2))
        return grad.view(Fn, B, D)

    def __call__(self, z: torch.Tensor) -> torch.Tensor:
        """``z [F, B, D]`` -> the linearised cost ``[F, B]``, differentiable in z (the reference
        for ``gradient``; ``value`` computes the same without autograd)."""
        with torch.enable_grad():
            return _Differentiable.apply(z, self)


class _Differentiable(torch.autograd.Function):
    """``LinearisedCost.value`` with autograd through the same formulas (for the tests)."""

    @staticmethod
    def forward(ctx, z, lin):  # noqa: D102
        ctx.lin = lin
        ctx.save_for_backward(z)
        return lin.value(z[:, :, None])[..., 0]

    @staticmethod
    def backward(ctx, grad_out):  # noqa: D102
        (z,) = ctx.saved_tensors
        return grad_out[..., None] * ctx.lin.gradient(z), None


def refine_linearised(cost: FrameCost, q0: torch.Tensor, evidence: FrameEvidence, q_prior: torch.Tensor | None,
                      steps: int) -> tuple[torch.Tensor, torch.Tensor]:
    """``frame.refine_poses`` on the linearised geometry (module docstring): ``q0 [F, B, D]`` ->
    ``(q [F, D], cost [F])``, per frame the iterate of lowest cost (linearised, or with
    ``refine.rescore`` exact)."""
    Fn, B, D = q0.shape
    q0 = q0.detach()
    lin = LinearisedCost(cost, q0, evidence, q_prior)
    z = torch.zeros_like(q0)
    adam = AdamSteps(z, cost.settings.step_sigmas)
    iterates = [z.clone()]
    for _ in range(steps):
        adam.step(lin.gradient(z))
        iterates.append(z.clone())
    Z = torch.stack(iterates, 2)  # [F, B, steps + 1, D]
    q_all = lin.q_of(Z).reshape(Fn, B * (steps + 1), D)
    if cost.settings.rescore:
        with torch.no_grad():
            c_all = cost(q_all, evidence, q_prior)  # [F, B (steps + 1)]
    else:
        c_all = lin.value(Z).reshape(Fn, B * (steps + 1))
    best = c_all.argmin(-1)  # [F]
    pick = torch.arange(Fn, device=q0.device)
    return q_all[pick, best], c_all[pick, best]
