"""The tracker: image line -> skin blobs -> batched particle filter over the body's DOFs.

``Tracker(config, rig, subject).run(frames)`` yields one ``FrameResult`` per stereo frame. It
is a composition of parts, each with one job, and one step over them:

- ``image_line`` (``imaging.ImageLine``): the stereo pair -> spread gradient map, shirt and skin
  masks; its colour intervals learned from the first frame (``tracking.colours``);
- ``blob_search`` (``tracking.BlobSearch``): the frame's face and hand blobs;
- ``initialiser`` (``tracking.Initialiser``): a first cloud at a (re-)initialisation;
- ``likelihood`` (``tracking.LikelihoodFactory``): each frame's log-likelihood, and the
  confidence of an estimate;
- ``hand_proposal`` (``tracking.HandProposal``): arms moved onto their hand blobs;
- ``filter`` / ``init_filter`` (``filters.ParticleFilter``): Condensation or the annealed
  filter, plain and for the start-up search;
- ``state`` (``tracking.TrackState``): the particles and the loss monitor.

The per-sequence phases (``perceive``, ``start_if_needed``, ``filter_step``, ``conclude``) are
the ones ``tracking.BatchTracker`` runs for each of its rows, on ``[S, N, D]`` particles.

Confidence of a frame, in [0, 1]: the estimate's shirt edge support (its silhouette edges lie
on the shirt region's boundary, in both images; ``tracker.confidence_offset_px``) times
exp(-d^2 / 2 sigma^2) for the mean distance d between the estimate's face and hands and the
blobs that were seen (``tracker.confidence_blob_sigma_mm``; ``confidence_no_blob_factor`` when
none was seen). The state of a frame (``tracking.state.STATES``) follows from it; frames before
a person is found (``tracking.evidence``) and unreadable frames carry no estimate (NaN).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Iterable, Iterator

import numpy as np
import torch

from torchmocap.blobs import BlobObservation, ShirtAnchor
from torchmocap.blobs.depth_edges import DepthEdges
from torchmocap.blobs.shirt_depth import ShirtDepth, measure_shirt_depth
from torchmocap.body import BodyModel, SubjectMeasurements
from torchmocap.filters import FilterConfig, ParticleFilter, StepResult, partitioned_step
from torchmocap.geometry.camera import StereoRig
from torchmocap.imaging import ImageLine, ImageMaps
from torchmocap.tracking.blob_search import BlobSearch
from torchmocap.tracking.colours import learn_image_line
from torchmocap.tracking.compute import resolve_device
from torchmocap.tracking.config import TrackConfig
from torchmocap.tracking.evidence import (CamerasSwapped, ShirtNotFound, colours_tool_hint, looks_swapped,
                                          person_problem, person_shirt, swapped_message)
from torchmocap.tracking.facing_evidence import frame_facing_evidence
from torchmocap.tracking.hand_proposal import ARM_DOFS, SIDES, HandProposal
from torchmocap.tracking.initialiser import Initialiser
from torchmocap.tracking.likelihood import LikelihoodFactory, torso_band_height_mm
from torchmocap.tracking.root_proposal import RootProposal
from torchmocap.tracking.state import TrackState
from torchmocap.tracking.turn_proposal import TurnProposal, chain

__all__ = ["FrameResult", "STAGES", "Tracker"]

STAGES = ("imaging", "blobs", "filter", "estimate")
"""The stages timed in ``FrameResult.timings_ms``."""


@dataclass
class FrameResult:
    """What the tracker says about one stereo frame (CPU tensors)."""

    index: int
    time_s: float
    q: torch.Tensor
    """``[D]`` the estimated configuration (rad; root translation mm); NaN without an estimate."""
    keypoints_mm: torch.Tensor
    """``[K, 3]`` the estimate's key points in the left camera frame; NaN without an estimate."""
    confidence: float
    """In [0, 1]; see the module docstring (0 without an estimate)."""
    edge_score: float
    """Mean spread-gradient value under the estimate's silhouette edges, in [0, 1]."""
    blob_error_mm: float
    """Mean distance of the estimate's head/hands to the seen blobs (nan when none was seen)."""
    state: str
    """``searching``, ``tracking``, ``lost`` or ``missing`` (``tracking.state.STATES``)."""
    blobs: BlobObservation
    timings_ms: dict[str, float] = field(default_factory=dict)
    shirt_support: float = float("nan")
    """The estimate's shirt edge support, in [0, 1] (``LikelihoodFactory.score``)."""
    note: str = ""
    """Why the frame has no estimate (empty otherwise)."""

    @property
    def confident(self) -> bool:
        return self.state == "tracking"

    @property
    def has_estimate(self) -> bool:
        """Whether ``q`` and ``keypoints_mm`` hold an estimate (not NaN)."""
        return bool(torch.isfinite(self.q).all())


class Tracker:
    """Markerless stereo tracker of one person (the paper's system, batched over particles).

    Args:
        config: the whole configuration (``TrackConfig``).
        rig: the calibrated stereo rig.
        subject: body measurements (defaults when None).
        fps: frame rate of the sequence (scales the motion noise).
    """

    def __init__(self, config: TrackConfig, rig: StereoRig, subject: SubjectMeasurements | None = None,
                 fps: float = 30.0):
        self.config = config
        self.device = resolve_device(config.compute.device)
        self.rig = rig
        self.fps = float(fps)
        t = config.tracker
        self.model = BodyModel(subject, config.body.kind, config.body.fk).to(self.device)
        self.sampler = self.model.edge_sampler(rig, config.body.edge_spacing_px, config.body.min_distance_mm)
        self.image_line = ImageLine(config.imaging, device=self.device)  # imaging.backend auto: by the device
        self.color_note = "configured colour intervals"
        self.colors_learned = False
        self.colour_frames = 0  # frames on which the colours were looked for
        self.color_news: str | None = None  # the colour note, until taken (``take_color_note``)
        self.swap_run = 0  # frames in a row whose shirt region triangulated behind the cameras
        self.started = False  # whether a person was ever found
        self.blob_search = BlobSearch(config, self.model, rig)
        self.depth_edges = DepthEdges(rig, jump_px=t.init_depth_jump_px) if t.init_depth_jump_px > 0 else None
        self.last_maps: ImageMaps | None = None  # the last step's image-line maps (None: it made none)
        self.likelihood = LikelihoodFactory(config, self.model, self.sampler, rig, self.device)
        self.initialiser = Initialiser(t, self.model, rig, config.filter.particles)
        sigma = self.model.noise_sigma * (t.reference_fps / self.fps) * t.noise_scale
        self.filter = ParticleFilter(config.filter, sigma, self.model.lower, self.model.upper)
        init_cfg = FilterConfig(**{**config.filter.__dict__, "annealing_layers": t.init_annealing_layers})
        self.init_filter = ParticleFilter(init_cfg, sigma, self.model.lower, self.model.upper)
        i = self.model.dof_names.index
        self.arm_cols = torch.tensor([[i(f"{side}_{j}") for j in ARM_DOFS] for side in SIDES])  # [2 arms, 4]
        self.hand_proposal = (HandProposal(self.model, t.hand_proposal_fraction, t.hand_proposal_reach_margin_mm)
                              if t.hand_proposal_fraction > 0 else None)
        self.root_proposal = (RootProposal(self.model, t.root_proposal_fraction,
                                           torso_band_height_mm(self.model.subject, config.cues.torso_band_mm),
                                           t.root_proposal_lateral_sigma_mm)
                              if t.root_proposal_fraction > 0 else None)
        self.turn_proposal = (TurnProposal(self.model, t.turn_proposal_fraction)
                              if t.turn_proposal_fraction > 0 else None)
        self.generator = torch.Generator(device=self.device).manual_seed(t.seed)
        self.N = config.filter.particles
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Forget the track (the next frame initialises); colours once learned stay learned."""
        self.state = TrackState()

    @property
    def q(self) -> torch.Tensor | None:
        """``[N, D]`` the particles (None before the first frame or after a loss)."""
        return self.state.q

    @property
    def reinitialisations(self) -> int:
        return self.state.reinitialisations

    @property
    def last_estimate(self) -> torch.Tensor | None:
        return self.state.last_estimate

    # ------------------------------------------------------------------ phases
    @property
    def colors_ready(self) -> bool:
        """Whether the image line's colours are known (configured, or learned)."""
        return self.colors_learned or not self.config.tracker.learn_colors

    def learn_colors_once(self, left: np.ndarray, right: np.ndarray, edges: np.ndarray | None = None) -> bool:
        """When ``tracker.learn_colors``, until they are found: the image line's colour
        intervals learned from the stereo pair (``tracking.colours.learn_image_line``), the
        note kept for ``take_color_note``; ``edges [2, H, W]``: ``frame_depth_edges``.

        Raises:
            CamerasSwapped: the shirt region triangulates behind the cameras.
            ShirtNotFound: no shirt colour showed a person in the first
                ``tracker.learn_colors_frames`` frames (the message names the colours tool).
        """
        if self.colors_ready:
            return True
        t = self.config.tracker
        self.colour_frames += 1
        try:
            line, self.color_note = learn_image_line(left, right, self.config.imaging, self.person_in, edges)
            self.image_line = ImageLine(line.config, device=self.device)
        except (ShirtNotFound, CamerasSwapped) as exc:
            swapped = isinstance(exc, CamerasSwapped)
            self.swap_run = self.swap_run + 1 if swapped else 0
            self.color_note = f"no shirt found yet: {exc}"
            if swapped and (self.swap_run >= t.swap_check_frames or self.colour_frames >= t.learn_colors_frames):
                raise
            if self.colour_frames >= t.learn_colors_frames:
                raise ShirtNotFound(
                    f"no shirt colour shows a person in the first {self.colour_frames} frames ({exc}); "
                    f"{colours_tool_hint()}") from None
            return False
        self.colors_learned = True
        self.color_news = self.color_note
        return True

    def colour_search_failure(self, sequence: str = "SEQ") -> ShirtNotFound | None:
        """At the end of a sequence: the error of a colour search that looked at frames and never
        found a shirt (the sequence ended before ``tracker.learn_colors_frames``), else None."""
        if self.colors_ready or not self.colour_frames:
            return None
        return ShirtNotFound(f"no shirt colour shows a person in any of the {self.colour_frames} frames of "
                             f"{sequence}; {colours_tool_hint(sequence)}")

    def frame_depth_edges(self, left: np.ndarray, right: np.ndarray) -> np.ndarray | None:
        """``[2, H, W]`` depth edges (``blobs.depth_edges``) of a frame that looks for the person."""
        looking = self.depth_edges is not None and (not self.colors_ready or self.state.starting)
        return self.depth_edges(left, right) if looking else None

    def person_in(self, maps: ImageMaps, edges: np.ndarray | None = None) -> tuple[str | None, ShirtAnchor | None]:
        """(why the maps ``[C, 1, H, W]`` show no person to start on or None, the shirt region
        as measured): the start-up's test (``evidence.person_problem``, the shirt
        cut at the pair's depth edges ``edges [2, H, W]`` if given: ``evidence.person_shirt``) with
        a blob search of its own (the track's learns the skin-coloured background frame by frame)."""
        maps, anchor = person_shirt(maps, self.rig, edges)
        shirt = anchor if anchor is not None and anchor.depth_mm > 0 else None
        if anchor is not None and anchor.depth_mm <= 0 and not looks_swapped(anchor, self.config.tracker):
            anchor = None  # two regions matched across the images, not swapped cameras
        blobs = BlobSearch(self.config, self.model, self.rig).find(maps, shirt, None, None, False)
        return person_problem(anchor, blobs, self.model.subject, self.config.tracker), anchor

    def swapped_shows_person(self, maps: ImageMaps, shirt: ShirtAnchor) -> bool:
        """Whether a shirt region behind the cameras (``shirt``, measured on ``maps``) means
        swapped cameras: it lies at a person's distance (``evidence.looks_swapped``) and the
        two images swapped show a person by the start-up's test."""
        if not looks_swapped(shirt, self.config.tracker):
            return False
        flipped = ImageMaps(maps.gradient.flip(0), maps.shirt.flip(0), maps.skin.flip(0))
        return self.person_in(flipped)[0] is None

    def take_color_note(self) -> str | None:
        """The colour note once, on the frame the colours were learned (for the console)."""
        note, self.color_news = self.color_news, None
        return note

    def image_maps(self, images: np.ndarray) -> ImageMaps:
        """``images [B, H, W, 3]`` uint8 RGB -> maps ``[B, 1, H, W]`` each, on the image line's
        backend (the kornia line runs on the tracker's device)."""
        if self.image_line.backend == "opencv":
            return self.image_line(images)
        return self.image_line(torch.from_numpy(images).to(self.device).permute(0, 3, 1, 2))

    def perceive(self, maps: ImageMaps, edges: np.ndarray | None = None) -> tuple[BlobObservation, ShirtAnchor | None]:
        """The frame's blobs, and at a (re-)initialisation the shirt region (its mask cut at the
        depth edges ``edges [2, H, W]`` when given), from this sequence's maps (``[C, 1, H, W]``
        each)."""
        st, cfg = self.state, self.config
        t = cfg.tracker
        need_shirt = st.starting and (t.init_anchor == "shirt" or cfg.blob_search.local_search or t.init_needs_person)
        shirt = None
        if need_shirt:
            maps, shirt = person_shirt(maps, self.rig, edges)
        if shirt is not None and shirt.depth_mm <= 0:
            if not self.started and self.swapped_shows_person(maps, shirt):  # before the first start: swapped?
                self.swap_run += 1
                if self.swap_run >= t.swap_check_frames:
                    raise CamerasSwapped(swapped_message(shirt))
            shirt = None
        elif shirt is not None:
            self.swap_run = 0
        blobs = self.blob_search.find(maps, shirt, st.last_estimate, st.last_blobs, st.settled(cfg))
        return blobs, shirt

    def start_if_needed(self, blobs: BlobObservation, shirt: ShirtAnchor | None) -> torch.Tensor | None:
        """At a (re-)initialisation on a frame that shows a person (``tracker.init_needs_person``,
        ``tracking.evidence.person_problem``): a fresh cloud ``[N, D]`` (also returned); else
        None (and, at a (re-)initialisation, the state stays ``starting``)."""
        if not self.state.starting:
            return None
        t = self.config.tracker
        if t.init_needs_person and person_problem(shirt, blobs, self.model.subject, t) is not None:
            return None
        q = self.initialiser(blobs, shirt, self.generator)
        self.state.start(q)
        self.started = True
        return q

    def no_estimate(self, index: int, time_s: float, state: str, note: str, blobs: BlobObservation | None = None,
                    timings: dict[str, float] | None = None) -> FrameResult:
        """A frame without an estimate (q and key points NaN, confidence 0) in ``state``."""
        nan = float("nan")
        return FrameResult(index, time_s, torch.full((self.model.D,), nan), torch.full((self.model.K, 3), nan), 0.0,
                           nan, nan, state, BlobObservation.missing() if blobs is None else blobs, timings or {}, nan,
                           note)

    def adaptive_amplification(self, blobs: BlobObservation) -> float | torch.Tensor:
        """``[D]`` per-DOF noise amplification of this frame (``tracker.adaptive_noise_mm``), or
        the filter's scalar when off: each arm's DOFs by its hand blob's distance from the last
        estimate's hand."""
        t, base = self.config.tracker, self.filter.cfg.amplification
        if t.adaptive_noise_mm <= 0 or self.state.last_estimate is None:
            return base
        predicted = self.blob_search.predicted_points(self.state.last_estimate)
        distance = torch.linalg.norm(blobs.positions_mm - predicted, dim=-1)  # [3]
        gain = (distance / t.adaptive_noise_mm).clamp(1.0, t.adaptive_noise_max) * blobs.present + ~blobs.present
        amp = torch.full((self.model.D,), float(base))
        amp[self.arm_cols] *= gain[1:, None]  # left arm by the left hand's blob, right by the right's
        return amp.to(self.device)

    def filter_step(self, q: torch.Tensor, log_w: torch.Tensor | None, log_likelihood, propose, searching: bool,
                    amplification=None, partition_factors=None) -> StepResult:
        """One filter step of ``q [..., N, D]``: the start-up filter while ``searching``, else
        partitioned sampling when ``partition_factors`` are given, else the configured filter
        (with ``amplification``, a scalar or per-DOF, default the configured one)."""
        if searching:
            return self.init_filter.step(q, log_w, log_likelihood, self.generator,
                                         amplification=self.config.tracker.init_amplification, propose=propose)
        if partition_factors is not None:
            f = self.filter
            return partitioned_step(q, log_w, partition_factors, f.sigma, f.lower, f.upper, self.generator,
                                    amplification=f.cfg.amplification, resampling=f.cfg.resampling,
                                    estimate=f.cfg.estimate)
        return self.filter.step(q, log_w, log_likelihood, self.generator, amplification=amplification, propose=propose)

    def conclude(self, index: int, time_s: float, estimate: torch.Tensor, maps: ImageMaps, blobs: BlobObservation,
                 searching: bool, timings: dict[str, float]) -> FrameResult:
        """Score the frame's estimate ``[D]`` (on the device), update the loss monitor and
        return the frame's result."""
        confidence, edge_score, blob_error, support = self.likelihood.score(estimate, maps, blobs)
        estimate = estimate.cpu()
        kp = self.model.keypoints(estimate[None].to(self.device))[0].cpu()
        state = self.state.conclude(self.config, searching, confidence, estimate, blobs, kp)
        return FrameResult(index, time_s, estimate, kp, confidence, edge_score, blob_error, state, blobs, timings,
                           support)

    def missing_result(self, index: int, time_s: float) -> FrameResult:
        """A frame that could not be read: no estimate, state ``missing`` (the track goes on
        from its particles on the next frame)."""
        return self.no_estimate(index, time_s, "missing", "the frame's images could not be read")

    # ------------------------------------------------------------------ step
    def step(self, left: np.ndarray | None, right: np.ndarray | None, index: int = 0,
             time_s: float | None = None) -> FrameResult:
        """Track one stereo frame (uint8 RGB ``[H, W, 3]`` each; None marks a missing frame)."""
        time_s = index / self.fps if time_s is None else time_s
        self.last_maps = None
        if left is None or right is None:  # a frame that could not be read
            return self.missing_result(index, time_s)
        timings: dict[str, float] = {}
        t0 = time.perf_counter()
        edges = self.frame_depth_edges(left, right)
        if not self.learn_colors_once(left, right, edges):
            return self.no_estimate(index, time_s, "searching", self.color_note)
        maps = self.last_maps = self.image_maps(np.stack((left, right)))  # [C, 1, H, W] each
        t1 = time.perf_counter()
        timings["imaging"] = (t1 - t0) * 1e3
        blobs, shirt = self.perceive(maps, edges)
        torso = self.measure_torso(maps)
        t2 = time.perf_counter()
        timings["blobs"] = (t2 - t1) * 1e3

        self.start_if_needed(blobs, shirt)
        st = self.state
        if st.starting:  # no person to start on: the filter does not run
            timings.update(filter=0.0, estimate=0.0)
            return self.no_estimate(index, time_s, "searching", self.why_not_started(blobs, shirt), blobs, timings)
        searching = st.searching(self.config)
        facing = self.facing(maps, blobs)
        fn = self.likelihood.make(maps, blobs, torso=torso, facing=facing, depth_mm=st.edge_depth_mm(searching))
        propose = self.proposal(blobs, torso, facing)
        partitioned = not searching and self.likelihood.partitions is not None
        result = self.filter_step(
            st.q, st.log_w, fn, propose, searching,
            amplification=None if searching or partitioned else self.adaptive_amplification(blobs),
            partition_factors=self.likelihood.make_partition_factors(maps, blobs, torso) if partitioned else None)
        st.q, st.log_w = result.q, result.log_w
        if self.device.type == "cuda":
            torch.cuda.synchronize()
        t3 = time.perf_counter()
        timings["filter"] = (t3 - t2) * 1e3

        out = self.conclude(index, time_s, result.estimate.detach(), maps, blobs, searching, timings)
        timings["estimate"] = (time.perf_counter() - t3) * 1e3
        return out

    def measure_torso(self, maps: ImageMaps) -> ShirtDepth | None:
        """The shirt region's lower-torso band as triangulated (``blobs.shirt_depth``, on the blob
        detector's NumPy rig), when the torso depth cue or the root proposal uses it; else None."""
        c = self.config.cues
        if not (c.torso_depth or self.root_proposal is not None):
            return None
        return measure_shirt_depth(maps.shirt, self.rig, c.torso_band_mm, host_rig=self.blob_search.detector.rig,
                                   mode_window_px=c.torso_mode_window_px)

    def facing(self, maps: ImageMaps, blobs: BlobObservation) -> float | None:
        """The frame's facing evidence in [-1, 1] (``tracking.facing_evidence``: the skin above
        the face blob's centroid) when the facing cue is on, else None."""
        if not self.config.cues.facing_weight:
            return None
        return frame_facing_evidence(maps.skin, blobs, float(self.rig.left.K[0, 0]),
                                     float(self.model.subject.head_radius), self.config.tracker)

    def proposal(self, blobs: BlobObservation, torso: ShirtDepth | None, facing: float | None = None):
        """The filter's ``propose`` of this frame: the turn proposal, the root proposal
        (``torso``), then the hand proposal (``blobs``; the hands either way as
        ``cues.hand_matching`` says at the facing evidence ``facing``), those configured."""
        turns = None if self.turn_proposal is None else self.turn_proposal.for_frame(self.generator)
        roots = None if self.root_proposal is None or torso is None else \
            self.root_proposal.for_shirt(torso, self.likelihood.torso_sigma_mm(torso), self.generator)
        hands = None if self.hand_proposal is None else \
            self.hand_proposal.for_blobs(blobs, self.generator, self.likelihood.hands_either_way(facing))
        return chain(turns, roots, hands)

    def why_not_started(self, blobs: BlobObservation, shirt: ShirtAnchor | None) -> str:
        """The note of a frame on which no person was found."""
        problem = person_problem(shirt, blobs, self.model.subject, self.config.tracker)
        return f"no person in view ({problem})"

    def run(self, frames: Iterable) -> Iterator[FrameResult]:
        """Track a sequence of frames (objects with ``index``, ``time_s``, ``left``, ``right``)."""
        for frame in frames:
            yield self.step(frame.left, frame.right, frame.index, frame.time_s)
