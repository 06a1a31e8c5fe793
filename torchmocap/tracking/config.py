"""The tracker's configuration: ``TrackerConfig`` and ``TrackConfig``, which nests every stage's.

Presets live in ``configs/*.yaml``. YAML is read with ``yaml.safe_load`` only; unknown keys and
wrong types are rejected with a message naming the file and the dotted key.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from torchmocap.blobs.config import BlobConfig
from torchmocap.body.config import BodyConfig
from torchmocap.cues.config import CueConfig
from torchmocap.filters.config import FilterConfig
from torchmocap.imaging.config import ImagingConfig
from torchmocap.tracking.blob_search_config import BlobSearchConfig
from torchmocap.schema import (ConfigError, choice, dataclass_from_dict, dataclass_to_dict, non_negative, positive,
                               read_yaml)

__all__ = ["BlobSearchConfig", "ComputeConfig", "ConfigError", "RefineConfig", "TrackerConfig", "TrackConfig", "load_config", "save_config", "config_from_dict",
           "config_to_dict", "replace_path"]


@dataclass(frozen=True)
class TrackerConfig:
    """The tracking method around the filter: start-up, priors, proposals, loss detection."""

    seed: int = 0
    """Seed of the filter's random generator (runs are reproducible per seed)."""
    reference_fps: float = 30.0
    """Frame rate the body table's per-DOF noise sigmas are meant for; sigmas scale by
    reference_fps / fps (a random walk's step shrinks with the frame interval)."""
    noise_scale: float = 1.0
    """Extra factor on every per-DOF noise sigma while tracking."""
    init_frames: int = 20
    """Frames after a (re-)initialisation run with the wider search below (0: none, as the
    paper)."""
    init_amplification: float = 2.0
    """Noise amplification during initialisation (the paper's omega, for the search phase)."""
    init_annealing_layers: int = 3
    """Annealing layers per frame during initialisation (1 = plain Condensation)."""
    init_anchor: str = "shirt"
    """Where the initial particles' root is drawn: ``shirt`` (around the pelvis implied by the
    shirt region seen in both images, else as ``face``), ``face`` (around the pelvis implied by
    the face blob, else as ``view``), ``view`` (anywhere in the field of view at
    ``init_depth_range_mm``; the paper gives no first guess)."""
    init_position_sigma_mm: float = 120.0
    """Spread of the initial root position around the one implied by the shirt or face."""
    init_pelvis_below_shirt: float = 0.18
    """The pelvis implied by the shirt: this fraction of the torso length above the shirt
    region's bottom (the hem hangs below the pelvis)."""
    init_pelvis_behind_shirt: float = 0.3
    """... and this fraction of the torso's depth radius behind the shirt's visible front."""
    init_depth_range_mm: tuple[float, float] = (1500.0, 5000.0)
    """Depths (mm) over which the ``view`` start spreads the root."""
    init_view_fraction: float = 0.8
    """The ``view`` start spreads the root over this fraction of the half field of view."""
    init_view_height_mm: float = 300.0
    """... shifted this far down (image v) from the optical axis (the pelvis is below the view's
    centre when the whole upper body is in view)."""
    init_yaw_sigma_rad: float = 0.6
    """Spread of the initial body turn around facing the camera."""
    init_lean_sigma_rad: float = 0.1
    """Spread of the initial lean (pitch) and tilt (roll) around upright."""
    init_neck_fraction: float = 0.3
    """The initial neck angles are drawn over this fraction of their limits."""
    lost_confidence: float = 0.2
    """A frame whose confidence is below this counts toward a loss (0: never lost)."""
    lost_frames: int = 15
    """Consecutive low-confidence frames after which the track is re-initialised."""
    confidence_blob_sigma_mm: float = 150.0
    """The confidence of a frame is its shirt edge support (``confidence_offset_px``) times
    exp(-d^2 / 2 sigma^2), d the mean distance of the estimate's face and hands from the blobs
    seen (mm)."""
    confidence_offset_px: float = 3.0
    """Shirt edge support: at each silhouette edge point of the estimate the shirt mask is read
    this far (px) to either side along the edge's normal; the support is the mean absolute
    difference of the two reads (1: the edge is a shirt boundary, 0: shirt or no shirt on both
    sides, as on noise, a bare wall or a shirt-coloured area), the smaller of the two cameras'."""
    confidence_no_blob_factor: float = 0.5
    """The blob factor of the confidence when no face or hand blob is seen at all."""
    tracking_confidence: float = 0.2
    """A frame's state is ``tracking`` only when its confidence is at least this; below it the
    state is ``searching`` in the start-up phase and ``lost`` after it."""
    init_needs_person: bool = True
    """(Re-)initialise only on a frame whose evidence shows a person: a shirt region in both
    images, of human size (``person_size_factor``) at a depth in ``person_depth_range_mm``
    with consistent disparity (``person_depth_agreement``), and a face blob above it. Frames
    before are ``searching``, with no estimate. False: start on the first frame (the paper)."""
    person_depth_range_mm: tuple[float, float] = (500.0, 10000.0)
    """Depths (mm) at which a shirt region can be the subject's."""
    person_size_factor: float = 2.0
    """The shirt region's height (mm) must lie within [torso_length / f, f (torso_length + arm
    length)] and its width within [shoulder_width / f, f (shoulder_width + 2 arm lengths)],
    f this factor (arm length = upper arm + forearm + hand; the subject's measurements)."""
    person_depth_agreement: float = 0.35
    """... and the depths of its top and bottom may differ by at most this fraction of their
    mean (a mismatched pair of regions triangulates to inconsistent depths)."""
    person_face_disparity_px: float = 3.0
    """... and the face blob's disparity (left minus right image column, px) may differ from the
    shirt region's by at most this (a face lies within ~0.2 m of the chest: under 1 px at 2.5 m
    on the paper's rig; a skin-coloured patch matched to another one of the other image, or one
    on the wall behind, does not). Scale with the image width."""
    init_depth_jump_px: float = 0.0
    """> 0: where the disparity jumps by more than this (rectified px, e.g. 2.5; ``blobs.depth_edges``)
    a frame that looks for the person has its shirt mask cut (clutter behind is another region)."""
    swap_check_frames: int = 3
    """Before the first initialisation: after this many frames in a row whose shirt region
    triangulates behind the cameras (negative disparity), the run stops: left and right seem
    swapped."""
    adaptive_noise_mm: float = 0.0
    """0: off. Otherwise an arm's motion noise is amplified, for the frame, by its hand blob's
    distance from the last estimate's hand over this (clamped to [1, ``adaptive_noise_max``]):
    a fast arm swing leaves the particles behind, and the blob says how far. Applies to the
    plain and annealed filters after the start-up phase (not to partitioned sampling)."""
    adaptive_noise_max: float = 3.0
    """Upper bound of the adaptive amplification."""
    shoulder_pair_limit_rad: float = 0.0
    """0: off. Otherwise a soft limit on the smaller of an arm's shoulder flexion and abduction:
    both large at once is an arm raised forward and then swung sideways past the vertical, which
    reaches the same hand position as a plain pose (the truth of the suite's motions has the
    smaller above 1.0 rad in 1% of frames) and lets a cloud that started on the wrong side of
    the shoulder reach its hand blob the wrong way round."""
    shoulder_pair_sigma_rad: float = 0.15
    """Width of that soft limit's Gaussian fall-off beyond the limit."""
    hand_proposal_fraction: float = 0.4
    """0: off. Otherwise, each frame, this fraction of the particles has an arm moved so that
    its hand lies on that hand's blob (closed-form IK, ``body.arm_ik``: the elbow from the
    shoulder-to-blob distance, the shoulder rotated least from the particle's own), chosen at
    random per arm, after the noise and before the weighing (``filters.step``'s ``propose``).
    Plain Gaussian noise cannot follow an arm that swings ~0.2 rad a frame in two joints at
    once; the blob says where the hand went. Partitioned sampling uses it only in its start-up
    phase."""
    hand_proposal_reach_margin_mm: float = 150.0
    """A hand blob up to this far beyond a particle's arm length still moves its arm (the
    straight arm points at the blob); farther blobs move none."""
    root_proposal_fraction: float = 0.1
    """0: off. Otherwise, each frame, this fraction of the particles has its root's x and z
    moved so that its torso point lies on the shirt region's measured lower-torso centre
    (``tracking.root_proposal``; the band of ``cues.torso_band_mm``, z noise
    ``cues.sigma_torso_px`` at the measured depth), chosen at random, after the noise and before
    the weighing, before the hand proposal. Noise alone cannot follow a person who walks 1 m
    away in 1.5 s."""
    root_proposal_lateral_sigma_mm: float = 20.0
    """The noise (mm) added to the x of the particles the root proposal moves."""
    turn_proposal_fraction: float = 0.0
    """0: off. Otherwise, each frame, this fraction of the particles is moved to its depth
    mirror (``tracking.turn_proposal``: the pose reflected in the frontal plane through the
    pelvis, left and right exchanged: the same silhouette facing the other way), at random,
    before the root and hand proposals; only the facing cue (``cues.facing_weight``) and the
    hand labels tell the two modes apart (docs/experiments.md §11.1)."""
    facing_face_fraction: float = 0.8
    """The facing cue's evidence (``cues.facing_weight``, ``tracking.facing_evidence``): +1 when
    at least this fraction of the upper half of a disc of the head's radius about the face
    blob's centroid is skin (mean of the two images; a face's forehead and eyes: 83-92 % on a
    clean front view of the tuning split, 56-83 % on a dark one), -1 at
    ``facing_back_fraction`` or less, linear between; 0 without a face blob or with a disc
    not inside its image."""
    facing_back_fraction: float = 0.55
    """See ``facing_face_fraction`` (a back view's blob is the nape, hair above it: 20-48 %)."""
    facing_min_radius_px: float = 8.0
    """No facing evidence when the head's radius at the face blob's depth is under this (px): a
    head 4.3 m or more from the paper's rig shows no hairline (a front view at 4-5 m: -1)."""
    upright_sigma_rad: float = 0.2
    """0: off. Otherwise a prior on the root's lean (pitch) and tilt (roll): a zero-mean
    Gaussian of this width. The silhouette barely changes when the torso leans toward the
    camera, so without a prior the lean drifts and takes the pelvis depth with it."""
    learn_colors: bool = True
    """Learn the shirt and skin colour intervals from the first frames (``imaging.colors``,
    ``tracking.colours``): the configured shirt colour when the image shows a person in it (the
    skin learned beside it), else the colour of the person's shirt found in the image (a
    saturated region of human size in both images with a face above it). A generic skin
    interval also takes wood, beige walls and posters. Set False when ``imaging`` holds
    intervals learned for the subject and camera (``python -m torchmocap.colors``)."""
    learn_colors_frames: int = 90
    """Frames (from the first) on which the colours are looked for (90: 3 s at 30 Hz, for a
    recording that starts before the person steps in); no shirt found by then, or by the end
    of a shorter sequence, stops the run with a message naming ``python -m torchmocap.colors``."""
    partitioned: bool = False
    """Partitioned sampling (MacCormick & Isard): each frame in three stages, root + neck (weighed
    by the torso's edges and the face blob), then each arm (its edges and its hand blob). The
    likelihood is the same product of cues, split by body part; the paper's is plain (False)."""

    def __post_init__(self):
        choice("tracker.init_anchor", self.init_anchor, ("shirt", "face", "view"))
        for key in ("reference_fps", "noise_scale", "init_amplification", "init_position_sigma_mm",
                    "init_yaw_sigma_rad", "init_lean_sigma_rad", "init_view_fraction", "adaptive_noise_max",
                    "shoulder_pair_sigma_rad", "confidence_blob_sigma_mm", "confidence_offset_px",
                    "person_depth_agreement", "person_face_disparity_px"):
            positive(f"tracker.{key}", getattr(self, key))
        for key in ("upright_sigma_rad", "hand_proposal_reach_margin_mm", "init_neck_fraction", "init_depth_jump_px"):
            non_negative(f"tracker.{key}", getattr(self, key))
        lo, hi = self.init_depth_range_mm
        if not 0 < lo < hi:
            raise ValueError(f"'tracker.init_depth_range_mm' must be two depths 0 < near < far, got "
                             f"{self.init_depth_range_mm!r}")
        lo, hi = self.person_depth_range_mm
        if not 0 < lo < hi:
            raise ValueError(f"'tracker.person_depth_range_mm' must be two depths 0 < near < far, got "
                             f"{self.person_depth_range_mm!r}")
        if not self.person_size_factor >= 1:
            raise ValueError(f"'tracker.person_size_factor' must be >= 1, got {self.person_size_factor!r}")
        for key in ("confidence_no_blob_factor", "tracking_confidence"):
            if not 0 <= getattr(self, key) <= 1:
                raise ValueError(f"'tracker.{key}' must be in [0, 1], got {getattr(self, key)!r}")
        for key in ("init_frames", "init_annealing_layers", "lost_frames", "learn_colors_frames", "swap_check_frames"):
            value = getattr(self, key)
            minimum = 1 if key in ("init_annealing_layers", "lost_frames", "learn_colors_frames",
                                   "swap_check_frames") else 0
            if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
                raise ValueError(f"'tracker.{key}' must be an integer >= {minimum}, got {value!r}")
        if not 0 <= self.hand_proposal_fraction <= 1:
            raise ValueError(f"'tracker.hand_proposal_fraction' must be in [0, 1], got {self.hand_proposal_fraction!r}")
        if not 0 <= self.root_proposal_fraction <= 1:
            raise ValueError(f"'tracker.root_proposal_fraction' must be in [0, 1], got {self.root_proposal_fraction!r}")
        non_negative("tracker.root_proposal_lateral_sigma_mm", self.root_proposal_lateral_sigma_mm)
        if not 0 <= self.turn_proposal_fraction <= 1:
            raise ValueError(f"'tracker.turn_proposal_fraction' must be in [0, 1], got {self.turn_proposal_fraction!r}")
        non_negative("tracker.facing_min_radius_px", self.facing_min_radius_px)
        if not 0 <= self.facing_back_fraction < self.facing_face_fraction <= 1:
            raise ValueError("'tracker.facing_back_fraction' and 'tracker.facing_face_fraction' must satisfy "
                             f"0 <= back < face <= 1, got {self.facing_back_fraction!r}, {self.facing_face_fraction!r}")
        if not 0 <= self.lost_confidence <= 1:
            raise ValueError(f"'tracker.lost_confidence' must be in [0, 1], got {self.lost_confidence!r}")


@dataclass(frozen=True)
class ComputeConfig:
    """How the work is done: device, memory chunks, compilation. None of it changes the method;
    results are equal up to float rounding."""

    device: str = "auto"
    """``cpu``, ``cuda`` or ``auto`` (cuda when available)."""
    chunk_particles: int = 500
    """The reference likelihood path (``cue_inputs`` + ``Likelihood``) is evaluated this many
    particles at a time (0 = all at once): the per-point buffers of 1000 particles x 2 cameras x
    ~930 edge points (15 MB each) spill out of the CPU caches; 500 at a time ran 1.3-1.6x faster
    on a 2-core machine (``docs/experiments.md``)."""
    fast_chunk_points: int = 1_100_000
    """The same for the fast path (Eq. 2/6 + Eq. 9), counted in edge points (particles x cameras
    x points per camera): each call takes ``fast_chunk_points // (cameras x points)`` particles
    (0 = all at once)."""
    compile: bool = False
    """``torch.compile`` the fast path's FK and edge points (``dynamic=False``): a compile of
    ~16 s on first use for each particle chunk shape and edge level (``fast.yaml`` keeps one
    level), then a faster filter step. Needs a C++ compiler, else the tracker warns, runs eagerly."""
    read_ahead_frames: int = 8
    """A sequence folder's frames are read and decoded this many frames ahead on a background
    thread, while the tracker works on earlier ones (0: read on the tracking thread)."""

    def __post_init__(self):
        choice("compute.device", self.device, ("auto", "cpu", "cuda"))
        for key in ("chunk_particles", "fast_chunk_points", "read_ahead_frames"):
            value = getattr(self, key)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ValueError(f"'compute.{key}' must be an integer >= 0, got {value!r}")


@dataclass(frozen=True)
class RefineConfig:
    """The differentiable refinement of the estimates (``track --refine``, ``python -m
    torchmocap.refine``, ``torchmocap.refine.RefineSettings``; docs/refinement.md). Angles in
    rad, the root translation in mm."""

    steps: int = 6
    """Adam steps of the per-frame refinement (``track --refine frame``)."""
    step_sigmas: float = 0.3
    """Adam's learning rate in units of each DOF's motion noise sigma (``BodyModel.noise_sigma``)."""
    prior_scale: float = 3.0
    """The prior towards the filter's estimate: a Gaussian of ``prior_scale * noise_sigma`` per DOF."""
    limit_sigma_rad: float = 0.02
    """Soft joint limits: a quadratic penalty beyond the body's limits of this sigma (angles)."""
    limit_sigma_mm: float = 10.0
    """... and of this sigma for the root translation."""
    candidates: int = 1
    """Poses refined per frame as one batch: the estimate, plus the filter's best ``candidates - 1`` particles."""
    linearise: bool = True
    """Per-frame refinement on the geometry linearised once a frame (the edge lines' knots and
    the blob model points by forward differences, one batched FK; the map reads, cues and
    priors exact at every step; ``refine.linear``): ~8x less CPU time a frame than a forward
    and backward of the exact cost every step, the same gain. False: every step through the
    exact cost (docs/refinement.md)."""
    fd_sigmas: float = 0.1
    """The forward-difference step of that linearisation, in noise sigmas per DOF."""
    rescore: bool = False
    """With ``linearise``: each frame keeps the iterate of lowest *exact* cost (all iterates
    scored in one more batched FK, ~1.35x the time); False: of lowest linearised cost (exact at
    the start, so the start is never beaten by a worse pose on that cost)."""
    trajectory_steps: int = 150
    """Adam steps of the trajectory refinement (``track --refine trajectory``)."""
    accel_sigma_rad: float = 0.02
    """Smoothness: a Gaussian on each angle's second difference (rad / frame^2) at 30 fps."""
    accel_sigma_mm: float = 6.0
    """... and on the root translation's second difference (mm / frame^2) at 30 fps."""
    smooth_closeness: float = 1.0
    """Smoother: the closeness to the estimates, a Gaussian of ``smooth_closeness * noise_sigma``."""

    def __post_init__(self):
        for key, least in (("steps", 0), ("candidates", 1), ("trajectory_steps", 0)):
            value = getattr(self, key)
            if isinstance(value, bool) or not isinstance(value, int) or value < least:
                raise ValueError(f"'refine.{key}' must be an integer >= {least}, got {value!r}")
        for key in ("step_sigmas", "prior_scale", "limit_sigma_rad", "limit_sigma_mm", "accel_sigma_rad",
                    "accel_sigma_mm", "smooth_closeness", "fd_sigmas"):
            positive(f"refine.{key}", getattr(self, key))


@dataclass(frozen=True)
class TrackConfig:
    """The whole tracker's configuration: one frozen dataclass per pipeline stage, then the
    method around the filter (``tracker``, ``blob_search``) and how it is computed (``compute``)."""

    body: BodyConfig = field(default_factory=BodyConfig)
    imaging: ImagingConfig = field(default_factory=ImagingConfig)
    blobs: BlobConfig = field(default_factory=BlobConfig)
    cues: CueConfig = field(default_factory=CueConfig)
    filter: FilterConfig = field(default_factory=FilterConfig)
    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    blob_search: BlobSearchConfig = field(default_factory=BlobSearchConfig)
    compute: ComputeConfig = field(default_factory=ComputeConfig)
    refine: RefineConfig = field(default_factory=RefineConfig)


def config_from_dict(data: dict, where: str = "<dict>") -> TrackConfig:
    """Nested dict -> ``TrackConfig``; missing keys take their defaults."""
    return dataclass_from_dict(TrackConfig, data, where)


def config_to_dict(cfg) -> dict:
    """``TrackConfig`` -> plain nested dict for YAML."""
    return dataclass_to_dict(cfg)


def load_config(path=None) -> "TrackConfig":
    """Read a YAML preset; ``None`` gives the defaults (= ``configs/paper_plus.yaml``)."""
    if path is None:
        return TrackConfig()
    path = Path(path)
    return config_from_dict(read_yaml(path, ConfigError, "config"), str(path))


def save_config(cfg, path) -> None:
    Path(path).write_text(yaml.safe_dump(config_to_dict(cfg), sort_keys=False))


def replace_path(cfg, dotted: str, value):
    """A copy of ``cfg`` with the field at ``dotted`` (e.g. ``filter.particles``) replaced."""
    head, _, rest = dotted.partition(".")
    if not rest:
        return dataclasses.replace(cfg, **{head: value})
    return dataclasses.replace(cfg, **{head: replace_path(getattr(cfg, head), rest, value)})
