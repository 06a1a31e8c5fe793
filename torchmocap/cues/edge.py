"""Edge cues: reading image maps at projected model points, and Eq. 1, 2 and 6 of the paper.

Conventions (docs/conventions.md):
- Pixel (u, v) = (column, row) with pixel centres at integer coordinates. ``grid_sample`` is
  called with ``align_corners=False``, so pixel u maps to the normalised coordinate
  (2u + 1) / W - 1 (and v to (2v + 1) / H - 1).
- Points outside the image read 0 (``padding_mode="zeros"``): a model edge outside the image
  meets no image edge.
- Shapes lead with the particle axis: points ``[N, C, P, 2]`` (N particles, C cameras, P points
  per camera), values and validity masks ``[N, C, P]``, log-likelihoods ``[N]``. Any number of
  leading batch axes may stand in for N (``[S, N, C, P, 2]`` -> ``[S, N]``).
- One map set per sequence (batched evaluation of S sequences, ``BatchTracker``): maps
  ``[S, C, 1, H, W]`` instead of ``[C, 1, H, W]``. The points' leading axes, flattened in
  row-major order into M rows, then hold S equal consecutive blocks, block s reading map set s:
  points ``[S, N, C, P, 2]`` or ``[S * N, C, P, 2]`` (the particles of S filters stacked, as a
  flattened ``q[S * N, D]`` produces them). All S * C maps are read by one ``grid_sample``.
- Every cue returns a log-likelihood up to an additive constant (the exponent of the paper's
  equation); larger is better, 0 is the best value.

Camera fusion (``per_camera``): True evaluates the cue per camera, each camera normalised by its
own count M of valid points, and multiplies the cameras' likelihoods (sums the logs): the
paper's implicit stereo (Section 2.3). False takes one mean over the valid points of all
cameras. A camera (or particle) without a single valid point gets the cue's worst value, as if
every point read g = 0 (Eq. 1: as if no edge were found), so that leaving the image never pays.

Nothing here syncs with the host; the shape checks are Python-only.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

from torchmocap.cues.config import SAMPLE_MODES

__all__ = [
    "pixels_to_grid",
    "sample_map",
    "sample_grid",
    "masked_mean",
    "log_p_edge_ssd",
    "log_p_edge_sad",
    "log_p_edge_search",
]


def _check_maps(maps: torch.Tensor, name: str = "maps") -> None:
    if maps.dim() not in (4, 5) or maps.shape[-3] != 1:
        raise ValueError(
            f"{name} must have shape [C, 1, H, W] (or [S, C, 1, H, W], one set per sequence), "
            f"got {tuple(maps.shape)}"
        )


def _check_points(maps: torch.Tensor, uv: torch.Tensor, name: str = "uv") -> None:
    if uv.dim() < 4 or uv.shape[-1] != 2:
        raise ValueError(f"{name} must have shape [N, C, P, 2], got {tuple(uv.shape)}")
    if uv.shape[-3] != maps.shape[-4]:
        raise ValueError(
            f"{name} has {uv.shape[-3]} cameras (shape {tuple(uv.shape)}) but the maps have "
            f"{maps.shape[-4]} (shape {tuple(maps.shape)})"
        )
    if maps.dim() == 5:
        rows = math.prod(uv.shape[:-3])
        if rows % maps.shape[0] != 0:
            raise ValueError(
                f"{name} has {rows} particle rows (shape {tuple(uv.shape)}), not a multiple of the "
                f"{maps.shape[0]} sequences of the maps (shape {tuple(maps.shape)})"
            )


def _as_groups(maps: torch.Tensor) -> torch.Tensor:
    """``[C, 1, H, W]`` -> ``[1, C, 1, H, W]``; ``[S, C, 1, H, W]`` unchanged (a view)."""
    return maps.unsqueeze(0) if maps.dim() == 4 else maps


def _sample_groups(maps: torch.Tensor, points: torch.Tensor, affine, mode: str) -> torch.Tensor:
    """The one ``grid_sample`` behind ``sample_map`` and ``sample_grid``.

    Args:
        maps: ``[C, 1, H, W]`` or ``[S, C, 1, H, W]`` (checked by the caller).
        points: ``[..., C, P, 2]`` whose flattened leading axes hold S equal blocks.
        affine: ``(scale, offset)``, each ``[2]``, of the map points -> grid coordinates, or
            None when the points are grid coordinates already.
        mode: "bilinear" or "nearest".
    Returns:
        ``[..., C, P]`` values.
    """
    groups = _as_groups(maps)
    s, c, _, h, w = groups.shape
    lead, p = points.shape[:-3], points.shape[-2]
    # One grid_sample batch entry per camera and sequence: the CPU kernel parallelises across
    # the batch only. [S, C, M, P, 2], a view (M = particles per sequence)
    pts = points.reshape(s, -1, c, p, 2).transpose(1, 2).to(maps.dtype)
    if affine is None:
        grid = pts
    elif pts.requires_grad and torch.is_grad_enabled():
        grid = torch.addcmul(affine[1], pts, affine[0])
    else:
        # Written straight into a dense grid: grid_sample reads a dense grid ~3x faster than
        # the edge sampler's [P, 2, N, C] layout (measured: 18 vs 60 ms for 4000 x 2 x 930
        # points), and the dense write costs about what the strided one did.
        grid = torch.empty(pts.shape, dtype=maps.dtype, device=maps.device)
        torch.addcmul(affine[1], pts, affine[0], out=grid)
    out = F.grid_sample(groups.reshape(s * c, 1, h, w), grid.reshape(s * c, -1, p, 2), mode=mode,
                        padding_mode="zeros", align_corners=False)  # [S * C, 1, M, P]
    return out.view(s, c, -1, p).transpose(1, 2).reshape(*lead, c, p)


def _grid_affine(height: int, width: int, like: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Scale and offset of the pixel -> [-1, 1] map: grid = uv * scale + offset."""
    scale = torch.tensor([2.0 / width, 2.0 / height], dtype=like.dtype, device=like.device)
    offset = torch.tensor([1.0 / width - 1.0, 1.0 / height - 1.0], dtype=like.dtype, device=like.device)
    return scale, offset


def pixels_to_grid(uv: torch.Tensor, height: int, width: int) -> torch.Tensor:
    """Map pixel coordinates to ``grid_sample``'s normalised coordinates (align_corners=False).

    Args:
        uv: ``[..., 2]`` pixels (u = column, v = row), pixel centres at integers.
        height, width: image size in pixels.
    Returns:
        ``[..., 2]`` with u -> (2u + 1) / W - 1 and v -> (2v + 1) / H - 1.

    >>> pixels_to_grid(torch.tensor([[0.0, 0.0], [3.0, 1.0]]), height=2, width=4)
    tensor([[-0.7500, -0.5000],
            [ 0.7500,  0.5000]])
    """
    scale, offset = _grid_affine(height, width, uv)
    return torch.addcmul(offset, uv, scale)


def sample_grid(maps: torch.Tensor, grid: torch.Tensor, mode: str = "bilinear") -> torch.Tensor:
    """Read maps at points given in normalised coordinates (see ``pixels_to_grid``).

    For callers that fold the pixel normalisation into the projection matrix, which saves one
    pass over the points.

    Args:
        maps: ``[C, 1, H, W]``, one map per camera, or ``[S, C, 1, H, W]``, one set per
            sequence (see the module docstring).
        grid: ``[N, C, P, 2]`` (or ``[..., C, P, 2]``) normalised coordinates in [-1, 1].
        mode: "bilinear" or "nearest" (rounds half to even, as ``grid_sample`` does).
    Returns:
        ``[N, C, P]`` (or ``[..., C, P]``) map values, 0 outside the image.
    """
    _check_maps(maps)
    _check_points(maps, grid, "grid")
    if mode not in SAMPLE_MODES:
        raise ValueError(f"mode must be one of {SAMPLE_MODES}, got {mode!r}")
    return _sample_groups(maps, grid, None, mode)


def sample_map(maps: torch.Tensor, uv: torch.Tensor, mode: str = "bilinear") -> torch.Tensor:
    """Read one map per camera at pixel positions (the g_m / r_m of Eq. 2, 3 and 6).

    Args:
        maps: ``[C, 1, H, W]`` float maps (spread gradient map, shirt mask, ...), or
            ``[S, C, 1, H, W]``, one set per sequence: the points' flattened leading axes then
            hold S equal blocks, block s reading set s (see the module docstring).
        uv: ``[N, C, P, 2]`` (or ``[..., C, P, 2]``) pixels, pixel centres at integers. Points
            must be finite (NaN reads NaN in bilinear mode; mark such points invalid, the cues
            mask them out); points outside the image read 0.
        mode: "bilinear" (differentiable in uv) or "nearest".
    Returns:
        ``[N, C, P]`` (or ``[..., C, P]``) values, in the dtype of ``maps``. The result may be a
        transposed view; call ``.contiguous()`` if a dense layout is needed.

    >>> maps = torch.arange(6.0).reshape(1, 1, 2, 3)          # one camera, H=2, W=3
    >>> uv = torch.tensor([[[[1.0, 0.0], [1.5, 1.0], [5.0, 0.0]]]])
    >>> sample_map(maps, uv)
    tensor([[[1.0000, 4.5000, 0.0000]]])
    >>> two = torch.stack((maps, 10 * maps))                 # S=2 sequences: [2, 1, 1, 2, 3]
    >>> sample_map(two, torch.cat((uv, uv)))                 # rows [2 * 1, 1, 3, 2]: one per set
    tensor([[[ 1.0000,  4.5000,  0.0000]],
    <BLANKLINE>
            [[10.0000, 45.0000,  0.0000]]])
    """
    _check_maps(maps)
    _check_points(maps, uv)
    if mode not in SAMPLE_MODES:
        raise ValueError(f"mode must be one of {SAMPLE_MODES}, got {mode!r}")
    scale, offset = _grid_affine(maps.shape[-2], maps.shape[-1], maps)
    return _sample_groups(maps, uv, (scale, offset), mode)


def masked_mean(
    x: torch.Tensor, valid: torch.Tensor | None, per_camera: bool, empty_value: float
) -> torch.Tensor:
    """Mean of x over valid points, per camera and summed over cameras, or pooled.

    Args:
        x: ``[..., C, P]`` per-point terms.
        valid: ``[..., C, P]`` bool (None: all valid).
        per_camera: True: sum over cameras of each camera's mean; False: one mean over C x P.
        empty_value: the mean used where no point is valid.
    Returns:
        ``[...]``.
    """
    if valid is None:
        m = x.mean(-1)
        return m.sum(-1) if per_camera else m.mean(-1)
    if valid.shape != x.shape:
        valid = valid.expand(x.shape)
    s = torch.where(valid, x, torch.zeros((), dtype=x.dtype, device=x.device))
    # (a bool sum with dtype=int32 skips the int64 copy of the mask: 3x faster)
    if per_camera:
        total, count = s.sum(-1), valid.sum(-1, dtype=torch.int32)  # [..., C]
    else:
        total, count = s.sum((-2, -1)), valid.sum((-2, -1), dtype=torch.int32)  # [...]
    mean = torch.where(count > 0, total / count.clamp(min=1), torch.full((), empty_value, dtype=x.dtype, device=x.device))
    return mean.sum(-1) if per_camera else mean


def log_p_edge_ssd(
    g: torch.Tensor, valid: torch.Tensor | None, sigma_g: float, per_camera: bool = True
) -> torch.Tensor:
    """Eq. 2: SSD edge cue on the spread gradient map.

    log p_g(z|s) = -1 / (2 sigma_g^2 M_g) * sum_m (1 - g_m)^2, the sum over the M_g valid points.

    Args:
        g: ``[N, C, P]`` spread gradient values in [0, 1] at the model's edge points.
        valid: ``[N, C, P]`` bool (None: all valid).
        sigma_g: sigma_g (unitless).
        per_camera: see the module docstring.
    Returns:
        ``[N]`` log-likelihoods (<= 0); a camera without valid points counts as g = 0 everywhere.

    >>> g = torch.tensor([[[1.0, 0.0]]])
    >>> log_p_edge_ssd(g, None, sigma_g=1.0)     # -(0 + 1) / (2 * 2)
    tensor([-0.2500])
    """
    # Eq. 2: (1 - g_m)^2 summed over the valid points, divided by M_g
    mean_sq = masked_mean((1.0 - g).square(), valid, per_camera, empty_value=1.0)
    return mean_sq * (-0.5 / sigma_g**2)


def log_p_edge_sad(
    g: torch.Tensor, valid: torch.Tensor | None, sigma_g: float, per_camera: bool = True
) -> torch.Tensor:
    """Eq. 6: SAD edge cue p'_g on the spread gradient map.

    log p'_g(z|s) = -1 / (2 sigma_g^2) * (1 - (1 / M_g) sum_m g_m).

    Args and returns as ``log_p_edge_ssd``.

    >>> g = torch.tensor([[[1.0, 0.0]]])
    >>> log_p_edge_sad(g, None, sigma_g=1.0)     # -(1 - 0.5) / 2
    tensor([-0.2500])
    """
    if per_camera:
        # Eq. 6 per camera, summed over the cameras: sum_c (1 - (1/M_g,c) sum_m g_m)
        one_minus_mean = g.shape[-2] - masked_mean(g, valid, True, empty_value=0.0)
    else:
        # Eq. 6: 1 - (1/M_g) sum_m g_m over the valid points of all cameras
        one_minus_mean = 1.0 - masked_mean(g, valid, False, empty_value=0.0)
    return one_minus_mean * (-0.5 / sigma_g**2)


def _search_distances_sq(
    edge_map: torch.Tensor, uv: torch.Tensor, normal: torch.Tensor, search_px: int, mu_px: float, threshold: float
) -> torch.Tensor:
    """f(d_m, mu) of Eq. 1 for ``edge_map [S, C, 1, H, W]``, ``uv, normal [S, n, C, P, 2]`` ->
    ``[S, n, C, P]``."""
    s, c, _, h, w = edge_map.shape
    p = uv.shape[-2]
    dtype, device = edge_map.dtype, edge_map.device
    k = torch.arange(-search_px, search_px + 1, dtype=dtype, device=device)  # [K] offsets
    n_k = k.numel()
    scale, offset = _grid_affine(h, w, edge_map)
    # grid of every offset: (uv + k n) normalised = (uv scale + offset) + k (n scale)
    g0 = torch.addcmul(offset, uv.transpose(1, 2).to(dtype), scale)  # [S, C, n, P, 2]
    gn = normal.transpose(1, 2).to(dtype) * scale
    grid = torch.addcmul(g0.unsqueeze(-2), gn.unsqueeze(-2), k[:, None])  # [S, C, n, P, K, 2]
    grid = grid.reshape(s * c, -1, p * n_k, 2)
    vals = F.grid_sample(edge_map.reshape(s * c, 1, h, w), grid, mode="nearest", padding_mode="zeros",
                         align_corners=False)  # [S * C, 1, n, P * K]
    hit = (vals[:, 0] > threshold).reshape(s, c, -1, p, n_k).transpose(1, 2)  # [S, n, C, P, K]
    mu_sq = torch.full((), float(mu_px) ** 2, dtype=dtype, device=device)
    # Eq. 1: f(d_m, mu) = min(d_m^2, mu^2), d_m = |offset| of the nearest hit (mu if none)
    return torch.where(hit, k.square(), mu_sq).amin(-1)


def log_p_edge_search(
    edge_map: torch.Tensor,
    uv: torch.Tensor,
    normal: torch.Tensor,
    valid: torch.Tensor | None,
    search_px: int,
    mu_px: float,
    sigma: float,
    threshold: float = 0.5,
    per_camera: bool = True,
    chunk: int = 128,
) -> torch.Tensor:
    """Eq. 1: search along each model point's normal for the nearest image edge.

    log p(z|s) = -1 / (2 sigma^2 M) * sum_m f(d_m, mu),  f(nu, mu) = min(nu^2, mu^2),

    where d_m is the distance (pixels) from the m-th point to the nearest edge pixel found at the
    integer offsets -delta..delta along the normal (delta = ``search_px``), and d_m = mu when
    none is found. A pixel is an edge pixel where ``edge_map > threshold`` (points outside the
    image read 0, so they never hit when threshold >= 0). All 2 delta + 1 offsets are read in one
    nearest-neighbour ``grid_sample`` per chunk of particles (memory: chunk x C x P x
    (2 delta + 1) x 2 floats; chunks of ~100 particles ran 1.8x faster than all at once at
    N = 1000, C = 2, P = 1000, delta = 5).

    Args:
        edge_map: ``[C, 1, H, W]`` binary or gradient map (or ``[S, C, 1, H, W]``, one per
            sequence, as in ``sample_map``).
        uv: ``[N, C, P, 2]`` edge points (pixels).
        normal: ``[N, C, P, 2]`` unit image normals (one step along it = one pixel).
        valid: ``[N, C, P]`` bool (None: all valid).
        search_px: delta, search distance in each direction (pixels, integer >= 0).
        mu_px: mu, the distance charged when no edge is found (pixels).
        sigma: sigma of Eq. 1 (pixels).
        threshold: edge threshold on the map.
        per_camera: see the module docstring.
        chunk: particles per grid_sample call (over all S sequences together).
    Returns:
        ``[N]`` log-likelihoods; a camera without valid points counts as no edge found.
    """
    _check_maps(edge_map, "edge_map")
    _check_points(edge_map, uv)
    if normal.shape != uv.shape:
        raise ValueError(f"normal must have the shape of uv {tuple(uv.shape)}, got {tuple(normal.shape)}")
    lead = uv.shape[:-3]
    c, p = uv.shape[-3], uv.shape[-2]
    groups = _as_groups(edge_map)
    s = groups.shape[0]
    uv_n, normal_n = uv.reshape(s, -1, c, p, 2), normal.reshape(s, -1, c, p, 2)  # [S, n, C, P, 2]
    step = max(1, chunk // s)  # chunk particles of all S sequences together per grid_sample
    f = torch.cat([
        _search_distances_sq(groups, uv_n[:, i : i + step], normal_n[:, i : i + step], search_px, mu_px, threshold)
        for i in range(0, uv_n.shape[1], step)
    ], dim=1).reshape(*lead, c, p)
    # Eq. 1: -1 / (2 sigma^2 M) * sum_m f(d_m, mu)
    mean_f = masked_mean(f, valid, per_camera, empty_value=float(mu_px) ** 2)
    return mean_f * (-0.5 / sigma**2)
