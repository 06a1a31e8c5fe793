"""Configuration of the particle filter. Per-DOF noise sigmas and limits are body-specific and
are passed to the filter by the caller, not configured here."""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["FilterConfig", "ESTIMATORS", "RESAMPLING"]

ESTIMATORS: tuple[str, ...] = ("above_mean", "weighted_mean")
RESAMPLING: tuple[str, ...] = ("systematic", "multinomial")


@dataclass(frozen=True)
class FilterConfig:
    """Settings of the Condensation / annealed particle filter."""

    particles: int = 1000
    """N, particles per filter (the paper: 1000)."""

    amplification: float = 1.0
    """omega, the factor on every DOF's noise sigma in the update step (the paper's 1-D study
    used omega = 3 with 15 particles). The body's per-DOF sigmas are chosen for the frame rate
    already, so 1.0 applies them as given; raise it to widen the search after a loss."""

    annealing_layers: int = 1
    """Layers of the annealed particle filter (Deutscher et al. 2000) per frame; 1 = plain
    Condensation (one resample -> propagate -> weigh with the likelihood itself, beta = 1)."""

    survival_rate: float = 0.5
    """alpha: with annealing, each layer's exponent beta_m is chosen so that the effective
    sample size is alpha N (Deutscher et al. used 0.5)."""

    noise_decay: float = math.sqrt(0.5)
    """With annealing, layer m (0 = first, broadest) adds noise sigma * amplification *
    noise_decay^m. Deutscher et al. shrink the noise covariance by alpha per layer, i.e. the
    sigmas by sqrt(alpha) = sqrt(0.5)."""

    estimate: str = "above_mean"
    """'above_mean': plain mean of the particles whose weight is above the mean weight (as the
    authors' IVT framework does, robust to a long tail of poor particles); 'weighted_mean': the
    weighted mean of all particles."""

    resampling: str = "systematic"
    """'systematic' (one uniform offset per filter, lowest variance) or 'multinomial'."""

    def __post_init__(self) -> None:
        def is_int(v: object) -> bool:
            return isinstance(v, int) and not isinstance(v, bool)

        def is_num(v: object) -> bool:
            return isinstance(v, (int, float)) and not isinstance(v, bool)

        if not is_int(self.particles) or self.particles < 1:
            raise ValueError(f"filter.particles must be an integer >= 1, got {self.particles!r}")
        if not is_num(self.amplification) or not self.amplification >= 0:
            raise ValueError(f"filter.amplification must be a number >= 0, got {self.amplification!r}")
        if not is_int(self.annealing_layers) or self.annealing_layers < 1:
            raise ValueError(f"filter.annealing_layers must be an integer >= 1, got {self.annealing_layers!r}")
        if not is_num(self.survival_rate) or not 0 < self.survival_rate <= 1:
            raise ValueError(f"filter.survival_rate must be in (0, 1], got {self.survival_rate!r}")
        if not is_num(self.noise_decay) or not self.noise_decay > 0:
            raise ValueError(f"filter.noise_decay must be a number > 0, got {self.noise_decay!r}")
        if self.estimate not in ESTIMATORS:
            raise ValueError(f"filter.estimate must be one of {ESTIMATORS}, got {self.estimate!r}")
        if self.resampling not in RESAMPLING:
            raise ValueError(f"filter.resampling must be one of {RESAMPLING}, got {self.resampling!r}")
