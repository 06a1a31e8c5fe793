"""Configuration of the likelihood function (the cues and how they are fused).

The field docstrings are the documentation of each setting (they become ``--help`` text).
The validation here is cheap Python only; it never touches tensors.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = [
    "CueConfig",
    "EDGE_TERMS",
    "KNOWN_TERMS",
    "LIKELIHOOD_ALIASES",
    "SAMPLE_MODES",
    "parse_likelihood",
]

#: Single cues, named by the paper's equation number.
#: eq1: edge search along the normals (SSD of distances); eq2: spread gradient map, SSD;
#: eq6: spread gradient map, SAD (p'_g); eq3: region cue on the shirt mask;
#: eq9: 3-D distance of head and hands to the triangulated skin blobs, missing blobs allowed.
KNOWN_TERMS: frozenset[str] = frozenset({"eq1", "eq2", "eq3", "eq6", "eq9"})

#: The edge cues; a likelihood uses at most one of them (they measure the same thing).
EDGE_TERMS: frozenset[str] = frozenset({"eq1", "eq2", "eq6"})

#: Names of the paper's fused likelihoods: Eq. 4 = Eq. 2 x Eq. 3, Eq. 10 = Eq. 6 x Eq. 9.
LIKELIHOOD_ALIASES: dict[str, frozenset[str]] = {
    "eq4": frozenset({"eq2", "eq3"}),
    "eq10": frozenset({"eq6", "eq9"}),
}

SAMPLE_MODES: tuple[str, ...] = ("bilinear", "nearest")


def parse_likelihood(name: str) -> frozenset[str]:
    """Parse a likelihood name such as ``"eq6+eq9"`` into its set of cue terms.

    A name is one or more terms joined by ``+`` (case and spaces ignored): ``eq1``, ``eq2``,
    ``eq3``, ``eq6``, ``eq9``, or the aliases ``eq4`` (= ``eq2+eq3``) and ``eq10``
    (= ``eq6+eq9``). The product of the cues' likelihoods (Eq. 4's rule) is their sum in log
    space, so the order does not matter.

    Raises:
        ValueError: naming the unknown term, a repeated term, or more than one edge cue.

    >>> sorted(parse_likelihood("eq6+eq9"))
    ['eq6', 'eq9']
    >>> sorted(parse_likelihood("eq4"))
    ['eq2', 'eq3']
    """
    if not isinstance(name, str) or not name.strip():
        raise ValueError(f"likelihood must be a non-empty string like 'eq6+eq9', got {name!r}")
    terms: set[str] = set()
    for raw in name.lower().replace(" ", "").split("+"):
        if raw in LIKELIHOOD_ALIASES:
            parts = LIKELIHOOD_ALIASES[raw]
        elif raw in KNOWN_TERMS:
            parts = frozenset({raw})
        else:
            known = ", ".join(sorted(KNOWN_TERMS | set(LIKELIHOOD_ALIASES)))
            raise ValueError(
                f"unknown likelihood term {raw!r} in {name!r}; known terms: {known} "
                "(join them with '+', e.g. 'eq6+eq9')"
            )
        if terms & parts:
            raise ValueError(f"likelihood {name!r} names {sorted(terms & parts)} twice")
        terms |= parts
    edges = terms & EDGE_TERMS
    if len(edges) > 1:
        raise ValueError(
            f"likelihood {name!r} combines several edge cues {sorted(edges)}; use one of "
            "eq1 (search), eq2 (SSD) or eq6 (SAD)"
        )
    return frozenset(terms)


@dataclass(frozen=True)
class CueConfig:
    """Settings of the likelihood function p(z|s) (paper Sections 2-3).

    Scales: the spread gradient map and the shirt mask are in [0, 1], so the edge and region
    exponents (1 - g)^2, (1 - mean g) and (1 - r)^2 are means in [0, 1]; Eq. 9's exponent is a
    mean squared distance in mm^2; Eq. 1's is a mean squared distance in px^2.
    """

    likelihood: str = "eq6+eq9"
    """Which cues are multiplied (see ``parse_likelihood``). Default: Eq. 10, the paper's final
    choice (edge SAD on the spread gradient map times the 3-D distance cue)."""

    sigma_g: float = 0.15
    """sigma_g of Eq. 2 / 6 (unitless: the map is in [0, 1]). With 0.15, 1/(2 sigma_g^2) = 22.2,
    so the edge cue spans 22 nats between 'no edge anywhere' and 'edge everywhere', and a
    particle whose mean g is 0.1 better gains 2.2 nats (x9 weight): sharp enough to pull 1000
    particles onto the silhouette, flat enough that the weights of one generation do not
    collapse onto a single particle. With ``per_camera`` the cameras' terms add, so a stereo
    pair spans twice that. (The paper's 1-D study used sqrt(5) on a different, unnormalised
    scale; its value is not transferable.)"""

    sigma_r: float = 0.15
    """sigma_r of Eq. 3 (unitless, shirt mask in [0, 1]). Equal to sigma_g, as in the paper's
    1-D study (sigma_g = sigma_r), so Eq. 4 weighs edge and region alike."""

    sigma_d_mm: float = 45.0
    """sigma_d of Eq. 9 (mm). Triangulating a blob centroid at 2.5 m with a 110 mm baseline and
    f ~ 380 px moves it by z^2 / (f b) ~ 150 mm in depth per pixel of disparity; with the skin
    mask opened and the row-end disparity (``imaging``) the face and hand blobs of the rendered
    scenes lie within a few tens of mm of their model points. With 45 mm a mean error of 45 mm
    costs 0.5 nat, 90 mm 2 nats and 150 mm 5.6 nats, so the cue drags the particles toward the
    blobs (the paper's aim) without overruling the edge cue within the blobs' own noise. On the
    tracker issue's acceptance scenes (paper preset, 3 seeds) 35 / 45 / 60 / 80 mm gave 72.3 /
    72.8 / 75.4 / 83.5 mm."""

    blob_depth_weight: float = 1.0
    """Weight of the squared depth difference in Eq. 9's distances (1 = the paper's Euclidean
    distance). A blob's lateral position is known to about z / f ~ 7 mm per pixel at 2.5 m,
    its depth only to z^2 / (f b) ~ 150 mm per pixel of disparity, so its depth is the
    weakest number the tracker reads; a weight below 1 keeps a noisy blob depth from dragging
    the body back and forth."""

    sigma_search_px: float = 1.0
    """sigma of Eq. 1 (pixels). With mu_px = 5 the exponent spans mu^2 / (2 sigma^2) = 12.5
    nats between 'every edge found on the model line' and 'no edge found'."""

    search_px: int = 5
    """delta of Eq. 1: search distance along the normal in each direction (pixels)."""

    mu_px: float = 5.0
    """mu of Eq. 1: the distance charged when no edge is found (pixels); = search_px, so a
    miss costs as much as an edge at the end of the search range."""

    edge_threshold: float = 0.5
    """Eq. 1: a pixel is an edge pixel where the edge map exceeds this value."""

    sample_mode: str = "bilinear"
    """How maps are read at sub-pixel points: 'bilinear' (smooth, differentiable in uv) or
    'nearest' (the paper's integer pixel reads)."""

    per_camera: bool = True
    """True: the edge and region cues are evaluated per camera (each normalised by its own
    count M of valid points) and multiplied (implicit stereo, Section 2.3). False: one mean
    over the points of both cameras."""

    torso_depth: bool = True
    """Add the torso depth cue (``cues.torso_depth``): the depth of the model torso's axis at
    the middle of the shirt region's lower band against the band's depth triangulated from
    the left and right ends of its rows in the two shirt masks (dozens of rows, both ends each;
    independent of the body's cross-section). Frames without a shirt region have no term. It
    holds the torso where the silhouette alone puts a body wider or narrower than the model
    100-300 mm too far or too near (docs/experiments.md §18)."""

    sigma_torso_px: float = 0.3
    """sigma of the torso depth cue, in pixels of disparity (turned into mm at the measured
    depth: z^2 / (f B), ~150 mm per pixel at 2.5 m with the paper's rig, so 0.3 px ~ 45 mm).
    The band's mean is sub-pixel, but every row's ends are whole pixels of a binary mask and a
    straight, upright contour rounds the same way in every row, so it is not tighter than ~0.1-0.3 px."""

    torso_outlier_nats: float = 4.5
    """The torso depth cue's floor in nats (0: none, a plain Gaussian), mixed with its Gaussian
    (``cues.torso_depth.log_p_torso_depth``): a pose far from a band that is not the torso's (the
    shirt region merged with clutter of its colour, most frames of the dense level) loses at
    most about this much, where the Gaussian's pull grows without bound. 4.5: the Gaussian up
    to 3 sigma (0.9 px of disparity)."""

    torso_band_mm: float = 250.0
    """Height of the shirt region's band measured by the torso depth cue, from the region's
    bottom row (the hem) up (mm, turned into rows at the region's coarse depth): the waist and
    lower torso, below the shoulders and the raised arms."""

    torso_mode_window_px: float = 0.0
    """0: the band's centre is the interquartile mean of all its rows' midpoints, otherwise of
    the rows whose two contour ends lie in the disparity window of this width (px) that holds
    the most ends (``blobs.shirt_depth.modal_ends``). Clutter of the shirt's colour touching
    the region in one image moves a row's end there. Read by the torso depth cue and the root
    proposal. It has fewer frames over a pixel of error at every level of both splits, and it
    is not better in MPJPE (docs/experiments.md §16), so it is off."""

    facing_weight: float = 0.0
    """0: off. Otherwise the facing cue (``cues.facing``): each particle gains this many nats
    times the cosine between its face's direction and the direction to the cameras, times the
    frame's evidence in [-1, 1] (+1: skin above the face blob's centre, a face; -1: hair there,
    the blob is the nape; ``tracking.facing_evidence``, ``tracker.facing_face_fraction``,
    ``facing_back_fraction``). The silhouette does not tell a front view from a back view; the
    face does."""

    head_skin_weight: float = 0.0
    """0: off. Otherwise the head-skin cue (``cues.head_skin``): each particle gains this many
    nats times the agreement in [-1, 1] of the skin mask with its own head's predicted face (skin)
    and hair (no skin) where the cameras see them; heads imaged under
    ``tracker.facing_min_radius_px`` say nothing. It tells a back view from a front view."""

    hand_matching: str = "either"
    """Eq. 9's hand blobs: ``labelled`` (the left / right labels as the blob search gives them,
    the paper's) or ``either`` (the default: per particle, the labelling of the two hands that
    fits it best, ``cues.facing.log_p_distance_either_hands``; the hand proposal likewise moves
    each particle's arms onto the blobs labelled as they fit it, ``tracking.turn_proposal``):
    labels by image side or by the last estimate's facing then do not veto a particle that
    holds its arms the other way round (a start with crossed arms) or faces the other way. ``facing``: either way on frames whose facing evidence (``cues.facing_weight``) is
    negative (a nape seen), as labelled on the others. Not used by partitioned sampling."""

    def __post_init__(self) -> None:
        parse_likelihood(self.likelihood)
        for key in ("facing_weight", "head_skin_weight", "torso_mode_window_px", "torso_outlier_nats"):
            w = getattr(self, key)
            if not isinstance(w, (int, float)) or isinstance(w, bool) or not w >= 0:
                raise ValueError(f"cues.{key} must be a number >= 0, got {w!r}")
        if self.hand_matching not in ("labelled", "either", "facing"):
            raise ValueError(f"cues.hand_matching must be 'labelled', 'either' or 'facing', got {self.hand_matching!r}")
        if not isinstance(self.torso_depth, bool):
            raise ValueError(f"cues.torso_depth must be true or false, got {self.torso_depth!r}")
        for key in ("sigma_g", "sigma_r", "sigma_d_mm", "sigma_search_px", "mu_px", "sigma_torso_px",
                    "torso_band_mm"):
            value = getattr(self, key)
            if not isinstance(value, (int, float)) or isinstance(value, bool) or not value > 0:
                raise ValueError(f"cues.{key} must be a positive number, got {value!r}")
        w = self.blob_depth_weight
        if not isinstance(w, (int, float)) or isinstance(w, bool) or not 0 < w <= 1:
            raise ValueError(f"cues.blob_depth_weight must be a number in (0, 1], got {w!r}")
        if not isinstance(self.search_px, int) or isinstance(self.search_px, bool) or self.search_px < 0:
            raise ValueError(f"cues.search_px must be an integer >= 0, got {self.search_px!r}")
        if self.sample_mode not in SAMPLE_MODES:
            raise ValueError(f"cues.sample_mode must be one of {SAMPLE_MODES}, got {self.sample_mode!r}")
        if not isinstance(self.per_camera, bool):
            raise ValueError(f"cues.per_camera must be true or false, got {self.per_camera!r}")

    @property
    def terms(self) -> frozenset[str]:
        """The parsed cue terms of ``likelihood``."""
        return parse_likelihood(self.likelihood)
