"""Likelihood cues of the paper (Eq. 1-10), batched over particles and cameras.

Pure torch; the cues know nothing of files or bodies. Every cue returns a log-likelihood (the
exponent of the paper's equation, up to a constant) of shape ``[N]``.
"""

from torchmocap.cues.config import CueConfig, EDGE_TERMS, KNOWN_TERMS, LIKELIHOOD_ALIASES, parse_likelihood
from torchmocap.cues.distance import log_p_distance, log_p_distance_missing
from torchmocap.cues.edge import (
    log_p_edge_sad,
    log_p_edge_search,
    log_p_edge_ssd,
    masked_mean,
    pixels_to_grid,
    sample_grid,
    sample_map,
)
from torchmocap.cues.edge_grid import EdgeSums, log_p_edge_sad_grid, log_p_edge_ssd_grid, read_edge_sums
from torchmocap.cues.fusion import CueInputs, Likelihood, evaluate_log_likelihood, fuse, log_p_eq4, log_p_eq10
from torchmocap.cues.region import log_p_region, region_samples

__all__ = [
    "CueConfig",
    "CueInputs",
    "EDGE_TERMS",
    "EdgeSums",
    "KNOWN_TERMS",
    "LIKELIHOOD_ALIASES",
    "Likelihood",
    "evaluate_log_likelihood",
    "fuse",
    "log_p_distance",
    "log_p_distance_missing",
    "log_p_edge_sad",
    "log_p_edge_sad_grid",
    "log_p_edge_search",
    "log_p_edge_ssd",
    "log_p_edge_ssd_grid",
    "log_p_eq4",
    "log_p_eq10",
    "log_p_region",
    "masked_mean",
    "parse_likelihood",
    "pixels_to_grid",
    "read_edge_sums",
    "region_samples",
    "sample_grid",
    "sample_map",
]
