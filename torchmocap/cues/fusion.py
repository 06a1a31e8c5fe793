"""Fusion of cues (Eq. 4 and Eq. 10) and the configured likelihood function.

Independent cues are fused by multiplying their likelihoods (Section 2.3), i.e. by adding
their log-likelihoods. ``evaluate_log_likelihood`` evaluates the combination named by
``CueConfig.likelihood`` on one frame's observations (``CueInputs``) for all particles.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch

from torchmocap.cues.config import CueConfig, parse_likelihood
from torchmocap.cues.distance import log_p_distance_missing
from torchmocap.cues.edge import log_p_edge_sad, log_p_edge_search, log_p_edge_ssd, sample_grid, sample_map
from torchmocap.cues.region import log_p_region
from torchmocap.cues.torso_depth import log_p_torso_depth

__all__ = [
    "CueInputs",
    "Likelihood",
    "fuse",
    "log_p_eq4",
    "log_p_eq10",
    "evaluate_log_likelihood",
]


def fuse(*log_likelihoods: torch.Tensor) -> torch.Tensor:
    """Product of independent likelihoods = sum of their log-likelihoods (Eq. 4's rule)."""
    if not log_likelihoods:
        raise ValueError("fuse needs at least one log-likelihood")
    total = log_likelihoods[0]
    for term in log_likelihoods[1:]:
        total = total + term
    return total


def log_p_eq4(
    g: torch.Tensor,
    g_valid: torch.Tensor | None,
    shirt_mask: torch.Tensor,
    region_uv: torch.Tensor,
    region_valid: torch.Tensor | None,
    sigma_g: float,
    sigma_r: float,
    mode: str = "bilinear",
    per_camera: bool = True,
) -> torch.Tensor:
    """Eq. 4: edge SSD (Eq. 2) times region (Eq. 3).

    log p_{g,r} = -1/2 (sum (1 - g_m)^2 / (sigma_g^2 M_g) + sum (1 - r_m)^2 / (sigma_r^2 M_r)).

    Shapes as in ``log_p_edge_ssd`` and ``log_p_region``; returns ``[N]``.
    """
    # Eq. 4: p_{g,r} = p_g * p_r
    return log_p_edge_ssd(g, g_valid, sigma_g, per_camera) + log_p_region(
        shirt_mask, region_uv, region_valid, sigma_r, mode, per_camera
    )


def log_p_eq10(
    g: torch.Tensor,
    g_valid: torch.Tensor | None,
    model_points_mm: torch.Tensor,
    blob_positions_mm: torch.Tensor,
    blob_present: torch.Tensor,
    sigma_g: float,
    sigma_d_mm: float,
    per_camera: bool = True,
) -> torch.Tensor:
    """Eq. 10, the paper's final likelihood: edge SAD (Eq. 6) times 3-D distance (Eq. 9).

    log p = -1/2 ( (1/sigma_d^2) sum_i d_i / sum_i g(c_i) + (1/sigma_g^2) (1 - mean_m g_m) ),

    with Eq. 9's normalisation by the number of present blobs (see ``distance.py`` for why).
    Shapes as in ``log_p_edge_sad`` and ``log_p_distance_missing``; returns ``[N]``.
    """
    # Eq. 10: p = p'_g * p'_d
    return log_p_edge_sad(g, g_valid, sigma_g, per_camera) + log_p_distance_missing(
        model_points_mm, blob_positions_mm, blob_present, sigma_d_mm
    )


@dataclass(frozen=True, eq=False)
class CueInputs:
    """One frame's observations and the particles' projected model, as the cues need them.

    Only the members used by the configured terms must be given (the others may be None).
    """

    maps: torch.Tensor | None = None
    """``[C, 1, H, W]`` spread gradient map G in [0, 1] (Eq. 2, 6; Eq. 1 unless ``edge_map``)."""
    shirt: torch.Tensor | None = None
    """``[C, 1, H, W]`` shirt (foreground) mask in {0, 1} (Eq. 3)."""
    edge_uv: torch.Tensor | None = None
    """``[N, C, P, 2]`` model silhouette edge points (pixels)."""
    edge_normal: torch.Tensor | None = None
    """``[N, C, P, 2]`` unit image normals at the edge points (Eq. 1 only)."""
    edge_valid: torch.Tensor | None = None
    """``[N, C, P]`` bool, edge points in front of the camera and inside the image."""
    region_uv: torch.Tensor | None = None
    """``[N, C, R, 2]`` samples inside the projected body parts (Eq. 3)."""
    region_valid: torch.Tensor | None = None
    """``[N, C, R]`` bool validity of the region samples (None: all valid)."""
    model_points_mm: torch.Tensor | None = None
    """``[N, 3, 3]`` model head, left hand, right hand (mm, left camera frame) (Eq. 9)."""
    blob_positions_mm: torch.Tensor | None = None
    """``[3, 3]`` triangulated head, left hand, right hand blobs (mm, left camera frame)."""
    blob_present: torch.Tensor | None = None
    """``[3]`` bool, which blobs were found."""
    edge_map: torch.Tensor | None = None
    """``[C, 1, H, W]`` map searched by Eq. 1 (e.g. the unspread gradient); None: ``maps``."""
    edge_grid: torch.Tensor | None = None
    """``[N, C, P, 2]`` the edge points already in ``grid_sample`` coordinates
    (``pixels_to_grid``, e.g. with the normalisation folded into K); when given, Eq. 2 and 6
    read the map with it instead of ``edge_uv`` (saves one pass over the points)."""
    torso_depth_mm: torch.Tensor | None = None
    """``[N]`` the model torso point's depth per particle (mm; the torso depth cue, when
    ``CueConfig.torso_depth``)."""
    torso_measured_mm: torch.Tensor | float | None = None
    """The shirt band's measured depth (mm; a float, or ``[N]`` per particle); None: no term."""
    torso_sigma_mm: torch.Tensor | float | None = None
    """The torso depth cue's sigma at the measured depth (mm; as ``torso_measured_mm``)."""


def _need(inputs: CueInputs, term: str, *names: str) -> list[torch.Tensor]:
    missing = [n for n in names if getattr(inputs, n) is None]
    if missing:
        raise ValueError(f"likelihood term {term} needs CueInputs.{', CueInputs.'.join(missing)}")
    return [getattr(inputs, n) for n in names]


def evaluate_log_likelihood(
    cfg: CueConfig, terms: frozenset[str] | set[str] | None, inputs: CueInputs
) -> torch.Tensor:
    """Evaluate the fused log-likelihood of every particle.

    Args:
        cfg: sigmas, search settings, sample mode and camera fusion.
        terms: the cue terms (from ``parse_likelihood``); None: ``parse_likelihood(cfg.likelihood)``.
        inputs: the observations and the projected model.
    Returns:
        ``[N]`` log-likelihoods up to a constant (the sum of the terms' exponents).
    Raises:
        ValueError: naming the input a term needs and did not get.
    """
    if terms is None:
        terms = parse_likelihood(cfg.likelihood)
    parts: list[torch.Tensor] = []
    if "eq2" in terms or "eq6" in terms:
        name = "eq2" if "eq2" in terms else "eq6"
        if inputs.edge_grid is not None:
            (maps,) = _need(inputs, name, "maps")
            g = sample_grid(maps, inputs.edge_grid, cfg.sample_mode)
        else:
            maps, uv = _need(inputs, name, "maps", "edge_uv")
            g = sample_map(maps, uv, cfg.sample_mode)
        if name == "eq2":
            # Eq. 2
            parts.append(log_p_edge_ssd(g, inputs.edge_valid, cfg.sigma_g, cfg.per_camera))
        else:
            # Eq. 6
            parts.append(log_p_edge_sad(g, inputs.edge_valid, cfg.sigma_g, cfg.per_camera))
    if "eq1" in terms:
        uv, normal = _need(inputs, "eq1", "edge_uv", "edge_normal")
        edge_map = inputs.edge_map if inputs.edge_map is not None else _need(inputs, "eq1", "maps")[0]
        # Eq. 1
        parts.append(
            log_p_edge_search(
                edge_map, uv, normal, inputs.edge_valid, cfg.search_px, cfg.mu_px,
                cfg.sigma_search_px, cfg.edge_threshold, cfg.per_camera,
            )
        )
    if "eq3" in terms:
        shirt, ruv = _need(inputs, "eq3", "shirt", "region_uv")
        # Eq. 3
        parts.append(log_p_region(shirt, ruv, inputs.region_valid, cfg.sigma_r, cfg.sample_mode, cfg.per_camera))
    if "eq9" in terms:
        f, c, present = _need(inputs, "eq9", "model_points_mm", "blob_positions_mm", "blob_present")
        # Eq. 9
        parts.append(log_p_distance_missing(f, c, present, cfg.sigma_d_mm, cfg.blob_depth_weight))
    if cfg.torso_depth and inputs.torso_measured_mm is not None and parts:
        z, sigma = _need(inputs, "torso_depth", "torso_depth_mm", "torso_sigma_mm")
        parts.append(log_p_torso_depth(z, inputs.torso_measured_mm, sigma, cfg.torso_outlier_nats))
    if not parts:
        raise ValueError(f"no known likelihood term in {sorted(terms)}")
    # Eq. 4 / Eq. 10: the product of the cues is the sum of their log-likelihoods
    return fuse(*parts)


@dataclass(frozen=True)
class Likelihood:
    """The configured likelihood function: stores the config and its parsed terms.

    ``Likelihood(CueConfig())(inputs) -> [N]`` is ``evaluate_log_likelihood``.
    """

    cfg: CueConfig = field(default_factory=CueConfig)
    terms: frozenset[str] = field(init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "terms", parse_likelihood(self.cfg.likelihood))

    def __call__(self, inputs: CueInputs) -> torch.Tensor:
        return evaluate_log_likelihood(self.cfg, self.terms, inputs)
