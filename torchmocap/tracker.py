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

from .body import BodyModel, EdgeGrid, SubjectMeasurements
from .camera import StereoRig
from .config import ConfigError, TrackConfig
from .cues import Likelihood
from .filters import ParticleFilter, StepResult, partitioned_step
from .filters.config import FilterConfig
from .hand_proposal import HandProposal
from .tracker_likelihood import FAST_PATH_TERMS, TrackerLikelihood
from .imaging import (BlobDetector, BlobObservation, ImageLine, ShirtAnchor, SkinBackground, assign_nearest,
                      attached_to_shirt, find_shirt, local_blobs, matched_blobs)

__all__ = ["FrameResult", "Tracker", "resolve_device"]

ARM_JOINTS = ("shoulder_flex", "shoulder_abd", "shoulder_rot", "elbow")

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


def _merge_blobs(first: BlobObservation, second: BlobObservation) -> BlobObservation:
    """Rows of ``first`` where present, else those of ``second``."""
    use = first.present
    pick = lambda a, b: torch.where(use.view(-1, *([1] * (a.dim() - 1))), a, b)  # noqa: E731
    return BlobObservation(pick(first.positions_mm, second.positions_mm), first.present | second.present,
                           pick(first.centroids_px, second.centroids_px), pick(first.areas_px, second.areas_px))


class Tracker(TrackerLikelihood):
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
        self.shoulder_pair_cols = torch.tensor([[i(f"{side}_shoulder_flex"), i(f"{side}_shoulder_abd")]
                                                for side in ("left", "right")], device=self.device)
        self.arm_cols = torch.tensor([[i(f"{side}_{j}") for j in ARM_JOINTS] for side in ("left", "right")])
        self.partitions = self._make_partitions() if t.partitioned else None
        self.hand_proposal = HandProposal(self.model, t.hand_proposal_fraction) if t.hand_proposal_fraction > 0 else None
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
    def _predicted_blob_points(self) -> torch.Tensor | None:
        """``[3, 3]`` the last estimate's face and hand points (CPU), or None before one exists."""
        if self.last_estimate is None:
            return None
        poses = self.model.link_poses(self.last_estimate[None].to(self.device))
        return self.model.blob_points_from_links(poses)[0].cpu()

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

        from .colors import ColorError, learn_colors, learn_skin_for_shirt
        from .imaging.hsi import hue_in_interval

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

    def find_blobs(self, maps, shirt: ShirtAnchor | None) -> BlobObservation:
        """The frame's face and hand blobs (``_search_blobs``), each dropped unless it touches
        the shirt when ``tracker.blobs_attached_to_shirt`` (``imaging.attached_to_shirt``)."""
        blobs = self._search_blobs(maps, shirt)
        if self.config.tracker.blobs_attached_to_shirt:
            blobs = attached_to_shirt(blobs, maps.shirt, self.blob_radii_mm, float(self.rig.left.K[0, 0]))
        return blobs

    def _search_blobs(self, maps, shirt: ShirtAnchor | None) -> BlobObservation:
        """The frame's face and hand blob candidates.

        Once the particle cloud has settled (5 frames after a (re-)initialisation) each blob is
        searched near the last estimate's face and hand (``imaging.local_blobs``; a hand that
        ends on the face's skin component is missing); a row missed there may still take a blob of the
        global search (``_fallback_blobs``). At (re-)initialisation the face is searched above
        the shirt; before that, and for the hands at start-up, the paper's global search and
        labelling is used.
        """
        s = self.model.subject
        radii = self.blob_radii_mm
        skin = maps.skin.cpu()
        predicted = self._predicted_blob_points()
        if self.skin_background is not None:
            keep_out = None if predicted is None else self._blob_discs(predicted, radii, skin.shape[-2:])
            skin = self.skin_background.update(skin, keep_out)
        if self.q is not None and self.frames_since_init >= 5:
            local = local_blobs(skin, self.rig, predicted, radii, max_epipolar_px=self.config.blobs.max_epipolar_px,
                                area_factor=(4.0, 2.5, 2.5),  # the face blob includes the neck
                                row_edges=self.config.blobs.row_edge_disparity,
                                off_border=self.config.blobs.drop_border_blobs)
            if bool(local.present.all()):
                return local
            return _merge_blobs(local, self._fallback_blobs(skin, predicted, local))
        blobs = self.blob_detector(skin, self.last_blobs, None)
        if shirt is not None:  # the face just above the shirt's top, whatever global labelling said
            face = self.model.spec.blob_points[0].offset(s)  # head frame: x forward, z up
            guess = shirt.top_mm + torch.tensor([0.0, -(face[2] - 0.1 * s.torso_length), -face[0]])  # top ~ neck - 0.1 torso
            predicted = torch.zeros(3, 3)
            predicted[0] = guess
            head = local_blobs(skin, self.rig, predicted, radii, active=torch.tensor([True, False, False]),
                               max_epipolar_px=self.config.blobs.max_epipolar_px, window_factor=3.0,
                               row_edges=self.config.blobs.row_edge_disparity,
                               off_border=self.config.blobs.drop_border_blobs)
            # hands from the global search only within arm's reach of the shirt's shoulders
            reach = s.upper_arm_length + s.forearm_length + s.hand_length + 150.0
            shoulders = shirt.top_mm[None] + torch.tensor([[s.shoulder_width / 2, 0.0, 0.0],
                                                           [-s.shoulder_width / 2, 0.0, 0.0]])
            near = torch.cdist(blobs.positions_mm[1:], shoulders).min(-1).values < reach
            keep = torch.cat((torch.tensor([False]), near))
            blobs = _merge_blobs(head, blobs.only(keep))
        return blobs

    def _blob_discs(self, points_mm: torch.Tensor, radii_mm, size) -> torch.Tensor:
        """``[C, 1, H, W]`` bool: discs of 2.5 projected radii around ``points_mm [3, 3]``."""
        H, W = size
        uv, z = self.rig.project_with_depth(points_mm.to(torch.float64))  # [3, C, 2], [3, C]
        r = torch.tensor(radii_mm, dtype=torch.float64)[:, None] * float(self.rig.left.K[0, 0]) / z.clamp(min=100.0)
        v = torch.arange(H, dtype=torch.float64)[:, None]
        u = torch.arange(W, dtype=torch.float64)[None, :]
        d2 = (u - uv[..., 0, None, None]) ** 2 + (v - uv[..., 1, None, None]) ** 2  # [3, C, H, W]
        return (d2 < (2.5 * r[..., None, None]) ** 2).any(0)[:, None]

    def _fallback_blobs(self, skin: torch.Tensor, predicted: torch.Tensor, local: BlobObservation) -> BlobObservation:
        """The rows the local search missed, from every blob matched over the whole image.

        A missing row may take a matched blob (``imaging.assign_nearest``: the most rows, then
        the nearest to their predictions) that is plausible for it: the face within
        ``tracker.blob_gate_mm`` of its prediction; a hand within arm's reach (+ 250 mm) of the
        estimate's shoulder on its side and not where the face should be (200 mm). The hands are gated by
        reach, not by their predictions, so that a hand blob can pull a wrongly folded arm back.
        No row takes a blob within 150 mm, or in either image within 4 px, of one the local
        search has found.
        """
        s = self.model.subject
        blobs = matched_blobs(skin, self.rig, self.config.blobs)
        if len(blobs) == 0:
            return BlobObservation.missing()
        X = blobs.positions_mm.to(torch.float32)
        kp = self.model.keypoints(self.last_estimate[None].to(self.device))[0].cpu()
        names = self.model.keypoint_names
        anchors = torch.stack((predicted[0], kp[names.index("left_shoulder")], kp[names.index("right_shoulder")]))
        # + 250 mm: a fast swing drags the estimate's torso, and its shoulder, with it
        reach = s.upper_arm_length + s.forearm_length + s.hand_length + 250.0
        limits = torch.tensor([self.config.tracker.blob_gate_mm, reach, reach])
        allowed = torch.cdist(anchors, X) <= limits[:, None]  # [3, K]
        allowed[1:] &= torch.linalg.norm(X - predicted[0], dim=-1) >= 200.0
        # taken: a blob near one the local search found, in 3D or in either image (the same
        # region, matched to another partner in the other image: elsewhere in depth)
        pixel_gap = (blobs.centroids_px[:, None].float() - local.centroids_px[None]).norm(dim=-1).amin(-1)  # [K, 3]
        near = (torch.cdist(X, local.positions_mm) < 150.0) | (pixel_gap < 4.0)
        taken = (near & local.present[None, :]).any(-1)  # [K]
        allowed &= ~taken[None, :] & ~local.present[:, None]
        return blobs.labelled(assign_nearest(X, predicted, allowed))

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
