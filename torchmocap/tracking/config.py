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
from torchmocap.schema import ConfigError, choice, dataclass_from_dict, dataclass_to_dict, positive

__all__ = ["ConfigError", "TrackerConfig", "TrackConfig", "load_config", "save_config", "config_from_dict",
           "config_to_dict", "replace_path"]


@dataclass(frozen=True)
class TrackerConfig:
    """How the tracker initialises itself, notices a lost track and recovers."""

    device: str = "auto"
    """``cpu``, ``cuda`` or ``auto`` (cuda when available)."""
    seed: int = 0
    """Seed of the filter's random generator (runs are reproducible per seed)."""
    reference_fps: float = 30.0
    """Frame rate the body table's per-DOF noise sigmas are meant for; sigmas scale by
    reference_fps / fps (a random walk's step shrinks with the frame interval)."""
    noise_scale: float = 1.0
    """Extra factor on every per-DOF noise sigma while tracking."""
    init_frames: int = 20
    """Frames after a (re-)initialisation run with the wider search below."""
    init_amplification: float = 2.0
    """Noise amplification during initialisation (the paper's omega, for the search phase)."""
    init_annealing_layers: int = 3
    """Annealing layers per frame during initialisation (1 = plain Condensation)."""
    init_position_sigma_mm: float = 120.0
    """Spread of the initial root position around the one implied by the head blob."""
    init_yaw_sigma_rad: float = 0.6
    """Spread of the initial body turn around facing the camera."""
    lost_confidence: float = 0.2
    """A frame whose confidence is below this counts toward a loss."""
    lost_frames: int = 15
    """Consecutive low-confidence frames after which the track is re-initialised."""
    blob_gate_mm: float = 400.0
    """A blob farther than this from the prediction of a confident track is treated as missing."""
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
    once; the blob says where the hand went. Arms whose blob is missing, or more than 150 mm
    beyond the particle's arm length, are left alone. Partitioned sampling uses it only in its start-up phase."""
    upright_sigma_rad: float = 0.2
    """Prior on the root's lean (pitch) and tilt (roll): a zero-mean Gaussian of this width.
    The silhouette barely changes when the torso leans toward the camera, so without a prior the
    lean drifts and takes the pelvis depth with it."""
    learn_colors: bool = True
    """Learn the skin colour interval from the first frame (``torchmocap.imaging.colors``, with the shirt
    found by its configured colour) instead of using ``imaging.skin_hsi``: a generic skin
    interval also takes wood, beige walls and posters. Set False when ``imaging`` holds
    intervals learned for the subject and camera (``python -m torchmocap.imaging.colors``)."""
    skin_background: bool = True
    """Learn skin-coloured background (wood, beige, posters) over time and remove it from the
    skin mask before the blob search (``imaging.SkinBackground``); the paper has no such step."""
    blobs_attached_to_shirt: bool = True
    """Drop a face or hand blob whose centroid is not within ~2.5 of its radii of a shirt pixel
    in both images (``imaging.attached_to_shirt``): hands end sleeves and the face sits on the
    collar, skin-coloured balls and posters away from the person do not; the paper has no such
    step."""
    partitioned: bool = False
    """Partitioned sampling (MacCormick & Isard): each frame in three stages, root + neck
    (weighed by the torso's edges and the face blob), then each arm (its edges and its hand
    blob). The likelihood is the same product of cues, split by body part; the paper runs plain
    Condensation (False)."""
    chunk_particles: int = 500
    """The reference likelihood path (``cue_inputs`` + ``Likelihood``) is evaluated this many
    particles at a time (0 = all at once). Results are the same; the time is not: the per-point
    buffers of 1000 particles x 2 cameras x ~930 edge points (15 MB each) spill out of the CPU
    caches, 500 at a time run 1.3-1.6x faster (measured on this 2-core machine: N = 1000
    46-55 -> 35-38 ms, N = 10000 676 -> 408 ms)."""
    fast_chunk_points: int = 1_100_000
    """The same for the fast path (``Tracker.use_fast_path``: Eq. 2/6 + Eq. 9), counted in
    edge points (particles x cameras x points per camera): each call takes
    ``fast_chunk_points // (cameras x points)`` particles (0 = all at once). ~1.1 M measured
    best: fast.yaml (2 x 542 points) ran N = 10000 in 90 ms whole, 57 ms in chunks of 500,
    49-52 ms of 1000, 59-72 ms of 1500-2000 particles; the paper preset (2 x 1060 points) 172 ms
    in chunks of 1000 against 81-88 ms of 500 (2 threads, interleaved runs)."""

    compile: bool = False
    """``torch.compile`` the fast path's FK and edge points (``dynamic=False``): the filter step
    ran 25-30% faster (fast.yaml, 2 threads: N = 1000 5.7-7.5 -> 4.3-5.2 ms, N = 10000 51-56 ->
    38-42 ms), after a compile of ~16 s on first use (~3 s from inductor's cache) for each
    particle chunk shape. Needs a C++ compiler; without one the tracker warns and runs eagerly."""

    def __post_init__(self):
        choice("tracker.device", self.device, ("auto", "cpu", "cuda"))
        for key in ("reference_fps", "noise_scale", "init_amplification", "init_position_sigma_mm",
                    "init_yaw_sigma_rad", "blob_gate_mm", "upright_sigma_rad", "adaptive_noise_max",
                    "shoulder_pair_sigma_rad"):
            positive(f"tracker.{key}", getattr(self, key))
        for key in ("init_frames", "init_annealing_layers", "lost_frames", "chunk_particles", "fast_chunk_points"):
            value = getattr(self, key)
            minimum = 1 if key in ("init_annealing_layers", "lost_frames") else 0
            if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
                raise ValueError(f"'tracker.{key}' must be an integer >= {minimum}, got {value!r}")
        if not 0 <= self.hand_proposal_fraction <= 1:
            raise ValueError(f"'tracker.hand_proposal_fraction' must be in [0, 1], got {self.hand_proposal_fraction!r}")
        if not 0 <= self.lost_confidence <= 1:
            raise ValueError(f"'tracker.lost_confidence' must be in [0, 1], got {self.lost_confidence!r}")


@dataclass(frozen=True)
class TrackConfig:
    """The whole tracker's configuration: one frozen dataclass per pipeline stage."""

    body: BodyConfig = field(default_factory=BodyConfig)
    imaging: ImagingConfig = field(default_factory=ImagingConfig)
    blobs: BlobConfig = field(default_factory=BlobConfig)
    cues: CueConfig = field(default_factory=CueConfig)
    filter: FilterConfig = field(default_factory=FilterConfig)
    tracker: TrackerConfig = field(default_factory=TrackerConfig)


def config_from_dict(data: dict, where: str = "<dict>") -> TrackConfig:
    """Nested dict -> ``TrackConfig``; missing keys take their defaults."""
    return dataclass_from_dict(TrackConfig, data, where)


def config_to_dict(cfg) -> dict:
    """``TrackConfig`` -> plain nested dict for YAML."""
    return dataclass_to_dict(cfg)


def load_config(path=None) -> "TrackConfig":
    """Read a YAML preset; ``None`` gives the defaults (= ``configs/paper.yaml``)."""
    if path is None:
        return TrackConfig()
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"{path}: config file not found") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML ({exc})") from None
    return config_from_dict(data, str(path))


def save_config(cfg, path) -> None:
    Path(path).write_text(yaml.safe_dump(config_to_dict(cfg), sort_keys=False))


def replace_path(cfg, dotted: str, value):
    """A copy of ``cfg`` with the field at ``dotted`` (e.g. ``filter.particles``) replaced."""
    head, _, rest = dotted.partition(".")
    if not rest:
        return dataclasses.replace(cfg, **{head: value})
    return dataclasses.replace(cfg, **{head: replace_path(getattr(cfg, head), rest, value)})
