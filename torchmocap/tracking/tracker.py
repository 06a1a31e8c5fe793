"""The tracker: image line -> skin blobs -> batched particle filter over the body's DOFs.

``Tracker(config, rig, subject).run(frames)`` yields one ``FrameResult`` per stereo frame. It
initialises itself with no pose given: particles are drawn around the pose implied by the head
blob (or, without one, over the whole field of view) and the distance cue drags the cloud onto
the person within a few frames (the paper's Fig. 8), helped by a wider, annealed search for the
first ``tracker.init_frames`` frames. A track whose confidence stays low for
``tracker.lost_frames`` frames is re-initialised the same way.

Confidence of a frame, in [0, 1]: the mean spread-gradient value under the estimate's edges
(how well the silhouette fits) times exp(-d^2 / 2 (150 mm)^2) for the mean distance d between
the estimate's head and hands and the blobs that were seen.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field
from typing import Iterable, Iterator

import numpy as np
import torch

from torchmocap.body import BodyModel, EdgeGrid, SubjectMeasurements
from torchmocap.geometry.camera import StereoRig
from torchmocap.tracking.config import ConfigError, TrackConfig
from torchmocap.cues import Likelihood
from torchmocap.filters import ParticleFilter, StepResult, partitioned_step
from torchmocap.filters.config import FilterConfig
from torchmocap.tracking.hand_proposal import ARM_DOFS, SIDES, HandProposal
from torchmocap.tracking.blob_search import TrackerBlobs
from torchmocap.tracking.likelihood import FAST_PATH_TERMS, TrackerLikelihood
from torchmocap.blobs import BlobDetector, BlobObservation, ShirtAnchor, SkinBackground, find_shirt
from torchmocap.imaging import ImageLine

__all__ = ["FrameResult", "Tracker", "resolve_device"]

STAGES = ("imaging", "blobs", "filter", "estimate")


def resolve_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise ConfigError("tracker.device is 'cuda', but torch sees no CUDA device")
    return torch.device(name)


@dataclass
class FrameResult:
    """What the tracker says about one stereo frame (CPU tensors)."""

    index: int
    time_s: float
    q: torch.Tensor
    """``[D]`` the estimated configuration (rad; root translation mm)."""
    keypoints_mm: torch.Tensor
    """``[K, 3]`` the estimate's key points in the left camera frame."""
    confidence: float
    """In [0, 1]; see the module docstring."""
    edge_score: float
    """Mean spread-gradient value under the estimate's silhouette edges, in [0, 1]."""
    blob_error_mm: float
    """Mean distance of the estimate's head/hands to the seen blobs (nan when none was seen)."""
    state: str
    """``init`` (searching after a (re-)initialisation), ``tracking``, or ``missing`` (no images)."""
    blobs: BlobObservation
    timings_ms: dict[str, float] = field(default_factory=dict)

    @property
    def confident(self) -> bool:
        return self.state == "tracking"


def compiled_or_eager(fn):
    """``fn`` through ``torch.compile(dynamic=False)``; if compiling fails (no C++ compiler, an
    unsupported op), one warning and ``fn`` itself from then on."""
    state = {"fn": torch.compile(fn, dynamic=False), "tried": False}

    def call(*args):
        if state["tried"]:  # after the first call: no more catching (real errors stay errors)
            return state["fn"](*args)
        state["tried"] = True
        try:
            return state["fn"](*args)
        except Exception as err:  # noqa: BLE001 - a compile failure, whatever its type
            warnings.warn(f"tracker.compile: torch.compile failed ({type(err).__name__}: {err}); running eagerly",
                          stacklevel=2)
            state["fn"] = fn
            return fn(*args)

    return call


class Tracker(TrackerLikelihood, TrackerBlobs):
    """Markerless stereo tracker of one person (the paper's system, batched).

    Args:
        config: the whole configuration (``TrackConfig``).
        rig: the calibrated stereo rig.
        subject: body measurements (defaults when None).
        fps: frame rate of the sequence (scales the motion noise).
    """

    def __init__(self, config: TrackConfig, rig: StereoRig, subject: SubjectMeasurements | None = None,
                 fps: float = 30.0):
        self.config = config
        self.device = resolve_device(config.tracker.device)
        self.rig = rig
        self.fps = float(fps)
        self.model = BodyModel(subject, config.body.kind, config.body.fk).to(self.device)
        self.sampler = self.model.edge_sampler(rig, config.body.edge_spacing_px, config.body.min_distance_mm)
        self.image_line = ImageLine(config.imaging)
        self.blob_detector = BlobDetector(config.blobs, rig)
        self.likelihood = Likelihood(config.cues)
        self.needs_normals = "eq1" in self.likelihood.terms
        self.needs_region = "eq3" in self.likelihood.terms
        # The fast path: FK particle last -> edge points as grid_sample's grid -> Eq. 2/6 + Eq. 9
        # (the same numbers as the reference path through cue_inputs and Likelihood; the filter
        # step ~5x faster, scripts/benchmark.py).
        self.use_fast_path = (config.body.fk == "fused" and self.likelihood.terms <= FAST_PATH_TERMS
                              and self.sampler.same_image_size)  # one grid per camera batch: one size
        self.edge_grid = EdgeGrid(self.sampler, self.model.fused_fk.out_index[self.sampler.link_index]).to(self.device)
        self.frames_fn = self.model.fused_fk.frames_particles_last  # q -> FK frames, particle last
        self.grid_fn = self.edge_grid  # frames -> GridPoints
        if config.tracker.compile and self.use_fast_path:
            self.frames_fn, self.grid_fn = compiled_or_eager(self.frames_fn), compiled_or_eager(self.grid_fn)
        t = config.tracker
        sigma = self.model.noise_sigma * (t.reference_fps / self.fps) * t.noise_scale
        self.filter = ParticleFilter(config.filter, sigma, self.model.lower, self.model.upper)
        init_cfg = FilterConfig(**{**config.filter.__dict__, "annealing_layers": t.init_annealing_layers})
        self.init_filter = ParticleFilter(init_cfg, sigma, self.model.lower, self.model.upper)
        i = self.model.dof_names.index
        self.lean_cols = torch.tensor([i("root_pitch"), i("root_roll")], device=self.device)
        self.arm_cols = torch.tensor([[i(f"{side}_{j}") for j in ARM_DOFS] for side in SIDES])  # [2 arms, 4]
        self.shoulder_pair_cols = self.arm_cols[:, :2].to(self.device)  # flexion, abduction
        self.partitions = self._make_partitions() if t.partitioned else None
        self.hand_proposal = (HandProposal(self.model, t.hand_proposal_fraction)
                              if t.hand_proposal_fraction > 0 else None)
        self.skin_background = SkinBackground() if t.skin_background else None
        subject = self.model.subject
        # radii (mm) of the skin regions the blobs are: face (smaller than the head: hair), hands
        self.blob_radii_mm = (0.8 * subject.head_radius, subject.hand_radius, subject.hand_radius)
        self.colors_learned, self.color_note = False, "configured colour intervals"
        self.generator = torch.Generator(device=self.device).manual_seed(t.seed)
        self.N = config.filter.particles
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        self.q: torch.Tensor | None = None
        self.log_w: torch.Tensor | None = None
        self.frames_since_init = 0
        self.low_confidence_run = 0
        self.last_estimate: torch.Tensor | None = None
        self.last_blobs: BlobObservation | None = None
        self.reinitialisations = 0

    def initial_particles(self, blobs: BlobObservation, shirt: ShirtAnchor | None = None) -> torch.Tensor:
        """``[N, D]`` particles around a first guess of the root, arms anywhere in their limits.

        The guess comes from the shirt region seen in both images (its bottom is a little below
        the pelvis), else from the face blob (the pelvis sits torso_length + neck_to_head below
        the head centre), else it is spread over the whole view, 1.5-5 m away.
        """
        m, t, g = self.model, self.config.tracker, self.generator
        N, D = self.N, m.D
        dev = self.device
        u = torch.rand(N, D, generator=g, device=dev)
        q = m.lower + u * (m.upper - m.lower)
        i = m.dof_names.index
        q[:, i("neck_yaw"):i("neck_roll") + 1] *= 0.3
        s = m.subject
        noise = t.init_position_sigma_mm * torch.randn(N, 3, generator=g, device=dev)
        if shirt is not None:
            pelvis = shirt.bottom_mm.to(dev) + torch.tensor(
                [0.0, -0.18 * s.torso_length, 0.3 * s.torso_depth_radius], device=dev)
            q[:, 0:3] = pelvis + noise
        elif bool(blobs.present[0]):
            head = blobs.positions_mm[0].to(dev)
            # the blob is the face, a little in front of and below the head centre (body table)
            face = m.spec.blob_points[0].offset(s)  # in the head frame: x forward, z up
            pelvis = head + torch.tensor([0.0, s.torso_length + face[2], face[0]], device=dev)
            q[:, 0:3] = pelvis + noise
        else:
            z = 1500.0 + 3500.0 * torch.rand(N, generator=g, device=dev)
            half_w = z * self.rig.width / 2 / float(self.rig.left.K[0, 0])
            half_h = z * self.rig.height / 2 / float(self.rig.left.K[1, 1])
            q[:, 0] = (2 * torch.rand(N, generator=g, device=dev) - 1) * half_w * 0.8
            q[:, 1] = (2 * torch.rand(N, generator=g, device=dev) - 1) * half_h * 0.8 + 300.0
            q[:, 2] = z
        q[:, i("root_yaw")] = t.init_yaw_sigma_rad * torch.randn(N, generator=g, device=dev)
        q[:, i("root_pitch")] = 0.1 * torch.randn(N, generator=g, device=dev)
        q[:, i("root_roll")] = 0.1 * torch.randn(N, generator=g, device=dev)
        return m.clamp(q)

    # ------------------------------------------------------------------ step
    def _adaptive_amplification(self, blobs: BlobObservation) -> float | torch.Tensor:
        """``[D]`` per-DOF noise amplification of this frame (``tracker.adaptive_noise_mm``), or
        the filter's scalar when off: each arm's DOFs by its hand blob's distance from the last
        estimate's hand."""
        t, base = self.config.tracker, self.filter.cfg.amplification
        if t.adaptive_noise_mm <= 0 or self.last_estimate is None:
            return base
        distance = torch.linalg.norm(blobs.positions_mm - self._predicted_blob_points(), dim=-1)  # [3]
        gain = (distance / t.adaptive_noise_mm).clamp(1.0, t.adaptive_noise_max) * blobs.present + ~blobs.present
        amp = torch.full((self.model.D,), float(base))
        amp[self.arm_cols] *= gain[1:, None]  # left arm by the left hand's blob, right by the right's
        return amp.to(self.device)

    def _learn_colors(self, left: np.ndarray) -> None:
        """Replace the image line's colour intervals by ones learned from this (left) image
        (``colors.learn_colors``, automatic mode). A learned shirt hue range that misses the
        configured one (a large wood panel taken for the shirt) is not trusted: then only the
        skin is learned, with the shirt found by its configured colour."""
        import dataclasses

        from torchmocap.imaging.colors import ColorError, learn_colors, learn_skin_for_shirt
        from torchmocap.imaging.hsi import hue_in_interval

        self.colors_learned = True
        imaging = self.config.imaging
        try:
            learned = learn_colors(left, imaging=imaging)
            h_lo, h_hi = learned.shirt_hsi[:2]
            mid = torch.tensor([h_lo, h_hi, 0.5 * (h_lo + h_hi) if h_lo <= h_hi else (0.5 * (h_lo + h_hi + 360)) % 360])
            if bool(hue_in_interval(mid, *imaging.shirt_hsi[:2]).any()):
                shirt, skin = tuple(learned.shirt_hsi), tuple(learned.skin_hsi)
            else:
                shirt, skin = imaging.shirt_hsi, tuple(learn_skin_for_shirt(left, imaging.shirt_hsi, imaging))
        except ColorError as exc:
            self.color_note = f"kept the configured colour intervals: {exc}"
            return
        self.image_line = ImageLine(dataclasses.replace(imaging, shirt_hsi=shirt, skin_hsi=skin))
        r = lambda iv: tuple(round(float(v), 3) for v in iv)  # noqa: E731
        self.color_note = f"learned from the first frame: shirt_hsi {r(shirt)}, skin_hsi {r(skin)}"

    def step(self, left: np.ndarray | None, right: np.ndarray | None, index: int = 0,
             time_s: float | None = None) -> FrameResult:
        """Track one stereo frame (uint8 RGB ``[H, W, 3]`` each; None marks a missing frame)."""
        time_s = index / self.fps if time_s is None else time_s
        timings: dict[str, float] = {}
        if left is None or right is None:  # a frame that could not be read: keep the last estimate
            q = self.last_estimate if self.last_estimate is not None else self.model.rest_pose.cpu()
            kp = self.model.keypoints(q[None].to(self.device))[0].cpu()
            return FrameResult(index, time_s, q.clone(), kp, 0.0, 0.0, float("nan"), "missing",
                               BlobObservation.missing(), timings)
        t0 = time.perf_counter()
        if self.config.tracker.learn_colors and not self.colors_learned:
            self._learn_colors(left)
        pair = np.stack((left, right))  # [C, H, W, 3] uint8 RGB
        if self.config.imaging.backend == "opencv":
            maps = self.image_line(pair)
        else:  # both images as one batch on the tracker's device
            maps = self.image_line(torch.from_numpy(pair).to(self.device).permute(0, 3, 1, 2))
        t1 = time.perf_counter()
        timings["imaging"] = (t1 - t0) * 1e3
        shirt = find_shirt(maps.shirt, self.rig) if self.q is None else None
        blobs = self.find_blobs(maps, shirt)
        t2 = time.perf_counter()
        timings["blobs"] = (t2 - t1) * 1e3

        if self.q is None:
            self.q, self.log_w = self.initial_particles(blobs, shirt), None
            self.frames_since_init = 0
        searching = self.frames_since_init < self.config.tracker.init_frames
        fn = self.make_log_likelihood(maps, blobs)
        propose = None if self.hand_proposal is None else self.hand_proposal.for_blobs(blobs, self.generator)
        if searching:
            amp = self.config.tracker.init_amplification
            result: StepResult = self.init_filter.step(self.q, self.log_w, fn, self.generator, amplification=amp,
                                                       propose=propose)
        elif self.partitions is not None:
            f = self.filter
            result = partitioned_step(self.q, self.log_w, self.make_partition_factors(maps, blobs), f.sigma,
                                      f.lower, f.upper, self.generator, amplification=f.cfg.amplification,
                                      resampling=f.cfg.resampling, estimate=f.cfg.estimate)
        else:
            result = self.filter.step(self.q, self.log_w, fn, self.generator,
                                      amplification=self._adaptive_amplification(blobs), propose=propose)
        self.q, self.log_w = result.q, result.log_w
        if self.device.type == "cuda":
            torch.cuda.synchronize()
        t3 = time.perf_counter()
        timings["filter"] = (t3 - t2) * 1e3

        estimate = result.estimate.detach()
        confidence, edge_score, blob_error = self.score(estimate, maps, blobs)
        estimate = estimate.cpu()
        kp = self.model.keypoints(estimate[None].to(self.device))[0].cpu()
        state = "init" if searching else "tracking"
        self.frames_since_init += 1
        if not searching and confidence < self.config.tracker.lost_confidence:
            self.low_confidence_run += 1
            if self.low_confidence_run >= self.config.tracker.lost_frames:
                self.q, self.log_w = None, None  # re-initialise on the next frame
                self.low_confidence_run = 0
                self.reinitialisations += 1
        else:
            self.low_confidence_run = 0
        self.last_estimate = estimate
        self.last_blobs = blobs
        timings["estimate"] = (time.perf_counter() - t3) * 1e3
        return FrameResult(index, time_s, estimate, kp, confidence, edge_score, blob_error, state, blobs, timings)

    def run(self, frames: Iterable) -> Iterator[FrameResult]:
        """Track a sequence of frames (objects with ``index``, ``time_s``, ``left``, ``right``)."""
        for frame in frames:
            yield self.step(frame.left, frame.right, frame.index, frame.time_s)
