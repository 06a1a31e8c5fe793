"""The tracker's per-frame likelihood: the prior, the cues' inputs, the fast and reference paths.

``LikelihoodFactory(config, model, sampler, rig, device).make(maps, blobs)`` is one frame's
``q [N, D] -> log p(z | q) [N]``: the configured cues (``torchmocap.cues``) on the frame's maps
and blobs plus the tracker's priors. Two paths give the same numbers: the reference path
(``cue_inputs`` + ``cues.Likelihood``; any likelihood, differentiable) and the fast path for
Eq. 2 / Eq. 6 + Eq. 9 (FK particle-last straight into ``grid_sample``'s grid; no gradients).
Both add the torso depth cue (``cues.torso_depth``) when it is on and the frame's shirt band
was measured (``make(..., torso=ShirtDepth)``).
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import torch

from torchmocap.blobs import BlobObservation
from torchmocap.blobs.shirt_depth import ShirtDepth
from torchmocap.body import BodyModel
from torchmocap.cues import (CueInputs, Likelihood, evaluate_log_likelihood, log_p_distance_missing,
                             log_p_edge_sad_grid, log_p_edge_ssd_grid, read_edge_sums, region_samples, sample_map)
from torchmocap.cues.facing import facing_towards_camera, log_p_distance_either_hands, log_p_facing
from torchmocap.cues.head_skin import head_directions, head_skin_agreement, log_p_head_skin
from torchmocap.cues.torso_depth import log_p_torso_depth
from torchmocap.tracking.compute import compiled_or_eager
from torchmocap.tracking.config import TrackConfig
from torchmocap.tracking.edge_levels import EdgeLevels

__all__ = ["FAST_PATH_TERMS", "LikelihoodFactory", "TorsoRows", "split_particles", "torso_band_height_mm"]

FAST_PATH_TERMS = frozenset({"eq2", "eq6", "eq9"})
"""Likelihood terms the fast path (``Tracker.use_fast_path``) evaluates; others take the reference path."""


def torso_band_height_mm(subject, band_mm: float) -> float:
    """Height (mm, along the torso axis from the pelvis) of the middle of the shirt band that
    ``blobs.shirt_depth.measure_shirt_depth`` measures: from the hem (``shirt_hem_below_pelvis``
    below the pelvis) up ``band_mm``."""
    return -float(subject.shirt_hem_below_pelvis) + 0.5 * float(band_mm)


class TorsoRows(NamedTuple):
    """The torso depth cue's measurement per particle, for rows of particles tied to rows of
    measurements (``BatchTracker``): ``depth_mm [N]`` and ``sigma_mm [N]`` (a row without a
    measurement: sigma inf, so its term is 0)."""

    depth_mm: torch.Tensor
    sigma_mm: torch.Tensor


def split_particles(q: torch.Tensor, chunk: int) -> tuple[torch.Tensor, ...]:
    """``q [N, D]`` in blocks of at most ``chunk`` particles (0: one block), as equal as they go,
    so that a compiled fast path sees one shape: 1000 in chunks of 521 -> 500 + 500."""
    n = q.shape[0]
    if chunk <= 0 or n <= chunk:
        return (q,)
    pieces = -(-n // chunk)
    return q.split(-(-n // pieces))


class LikelihoodFactory:
    """Builds each frame's log-likelihood, and scores an estimate.

    Args:
        config: the whole configuration (``cues``, ``body``, ``tracker`` priors, ``compute``).
        model: the body model, on ``device``.
        sampler: the model's silhouette edge sampler for the rig.
        rig: the stereo rig (``rig.cameras``: the map batch).
        device: where the particles live.

    Attributes:
        use_fast_path: whether ``make`` takes the fast path (fused FK, Eq. 2/6 + Eq. 9 only, one
            image size).
        partitions: (dof columns, edge sampler, blob row, share of the edge points) per body
            part, when ``tracker.partitioned``; else None.
    """

    def __init__(self, config: TrackConfig, model: BodyModel, sampler, rig, device: torch.device):
        self.config, self.model, self.sampler, self.rig, self.device = config, model, sampler, rig, device
        self.likelihood = Likelihood(config.cues)
        self.needs_normals = "eq1" in self.likelihood.terms
        self.needs_region = "eq3" in self.likelihood.terms
        # The fast path: FK particle last -> edge points as grid_sample's grid -> Eq. 2/6 + Eq. 9
        # (the same numbers as the reference path through cue_inputs and Likelihood; the filter
        # step ~5x faster, scripts/benchmark.py).
        self.use_fast_path = (config.body.fk == "fused" and self.likelihood.terms <= FAST_PATH_TERMS
                              and sampler.same_image_size)  # one grid per camera batch: one size
        # the fast path's edge points per distance level (frames -> GridPoints; body.adaptive_edge_spacing)
        compile_fast = config.compute.compile and self.use_fast_path
        self.edge_levels = EdgeLevels(model, rig, config.body.edge_spacing_px, config.body.min_distance_mm, sampler,
                                      device, compile=compile_fast, adaptive=config.body.adaptive_edge_spacing)
        self.edge_grid = self.edge_levels.grid(0)
        self.frames_fn = model.fused_fk.frames_particles_last  # q -> FK frames, particle last
        if compile_fast:
            self.frames_fn = compiled_or_eager(self.frames_fn)
        i = model.dof_names.index
        self.lean_cols = torch.tensor([i("root_pitch"), i("root_roll")], device=device)
        self.shoulder_pair_cols = torch.tensor([[i(f"{side}_shoulder_flex"), i(f"{side}_shoulder_abd")]
                                                for side in ("left", "right")], device=device)
        self.partitions = self._make_partitions() if config.tracker.partitioned else None
        # the torso depth cue's model point: the torso axis at the middle of the measured band
        # (the shirt region's rows from its hem up ``cues.torso_band_mm``)
        self.use_torso = config.cues.torso_depth
        self.pelvis_link = model.link_names.index("pelvis")
        self.torso_height_mm = torso_band_height_mm(model.subject, config.cues.torso_band_mm)
        # the facing cue (cues.facing): the head link's forward axis and centre
        self.facing_weight = config.cues.facing_weight
        self.head_link = model.link_names.index("head")
        self.neck_to_head_mm = float(model.subject.neck_to_head)
        self.hands_either = config.cues.hand_matching == "either"
        self.head_skin_weight = config.cues.head_skin_weight  # the head-skin cue (cues.head_skin)
        self.head_points = tuple(x.to(device) for x in head_directions())

    def _make_partitions(self):
        """(dof columns, edge sampler, blob row, share of the edge points) per partition."""
        m, b = self.model, self.config.body
        groups = [
            ([n for n in m.dof_names if n.startswith(("root_", "neck_"))], ("waist", "torso"), 0),
            ([n for n in m.dof_names if n.startswith("left_") and not n.startswith(("left_hip", "left_knee"))],
             ("left_upper_arm", "left_forearm"), 1),
            ([n for n in m.dof_names if n.startswith("right_") and not n.startswith(("right_hip", "right_knee"))],
             ("right_upper_arm", "right_forearm"), 2),
        ]
        out = []
        for dofs, parts, blob_row in groups:
            sampler = m.edge_sampler(self.rig, b.edge_spacing_px, b.min_distance_mm, parts=parts)
            cols = torch.tensor([m.dof_names.index(n) for n in dofs], device=self.device)
            out.append((cols, sampler, blob_row, sampler.num_points / self.sampler.num_points))
        return out

    def log_prior(self, q: torch.Tensor) -> torch.Tensor:
        """``q [N, D] -> [N]``: the upright prior on the root's lean and tilt (when
        ``tracker.upright_sigma_rad`` > 0), and (when
        ``tracker.shoulder_pair_limit_rad`` > 0) a soft limit on raising an arm by flexion and
        abduction at once."""
        t = self.config.tracker
        if t.upright_sigma_rad > 0:
            lean = q[:, self.lean_cols] / t.upright_sigma_rad
            log_p = -0.5 * (lean * lean).sum(-1)
        else:
            log_p = torch.zeros(q.shape[0], dtype=q.dtype, device=q.device)
        if t.shoulder_pair_limit_rad > 0:
            both = q[:, self.shoulder_pair_cols].amin(-1)  # [N, 2 arms]: the smaller of flex, abd
            over = (both - t.shoulder_pair_limit_rad).clamp(min=0.0) / t.shoulder_pair_sigma_rad
            log_p = log_p - 0.5 * (over * over).sum(-1)
        return log_p

    def torso_sigma_mm(self, torso: ShirtDepth) -> float:
        """The torso depth cue's sigma (mm) at a measurement's depth."""
        return self.config.cues.sigma_torso_px * torso.mm_per_px

    def torso_terms(self, torso: ShirtDepth | TorsoRows):
        """(measured depth, sigma) of the torso depth cue: floats for a ``ShirtDepth``, ``[N]``
        for ``TorsoRows``."""
        if isinstance(torso, TorsoRows):
            return torso.depth_mm, torso.sigma_mm
        return torso.depth_mm, self.torso_sigma_mm(torso)

    def torso_depth_from_links(self, link_poses: torch.Tensor) -> torch.Tensor:
        """``[N, L, 4, 4]`` -> ``[N]`` depth (mm) of the model torso point (the pelvis link's
        axis at ``torso_height_mm``)."""
        T = link_poses[:, self.pelvis_link]
        return T[:, 2, 2] * self.torso_height_mm + T[:, 2, 3]

    def torso_depth_from_frames(self, frames: torch.Tensor) -> torch.Tensor:
        """FK frames particle last ``[F, 3, 4, N]`` -> ``[N]``, as ``torso_depth_from_links``."""
        T = frames[self.model.fused_fk.out_index[self.pelvis_link]]  # [3, 4, N]
        return T[2, 2] * self.torso_height_mm + T[2, 3]

    def facing_from_links(self, link_poses: torch.Tensor) -> torch.Tensor:
        """``[N, L, 4, 4]`` -> ``[N]`` how far each face points at the cameras
        (``cues.facing.facing_towards_camera`` of the head link's forward axis and centre)."""
        T = link_poses[:, self.head_link]
        return facing_towards_camera(T[:, :3, 0], T[:, :3, 3] + T[:, :3, 2] * self.neck_to_head_mm)

    def facing_from_frames(self, frames: torch.Tensor) -> torch.Tensor:
        """FK frames particle last ``[F, 3, 4, N]`` -> ``[N]``, as ``facing_from_links``."""
        T = frames[self.model.fused_fk.out_index[self.head_link]]  # [3, 4, N]
        return facing_towards_camera(T[:, 0].T, (T[:, 3] + T[:, 2] * self.neck_to_head_mm).T)

    def head_skin(self, skin: torch.Tensor, R: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        """``[N]`` the head-skin cue (nats) of head links ``R [N, 3, 3]``, ``t [N, 3]`` on ``skin``."""
        centre = t + R[..., 2] * self.neck_to_head_mm
        agreement = head_skin_agreement(skin, centre, R, float(self.model.subject.head_radius), self.rig,
                                        *self.head_points, self.config.tracker.facing_min_radius_px)
        return log_p_head_skin(agreement, self.head_skin_weight)

    def hands_either_way(self, facing) -> bool | torch.Tensor:
        """Whether Eq. 9 takes the hands either way (``cues.hand_matching``): ``either`` always,
        ``facing`` where the frame's facing evidence (float, or ``[N]``) is negative."""
        if self.config.cues.hand_matching == "facing":
            return False if facing is None else facing < 0
        return self.hands_either

    def blob_term(self, model_points: torch.Tensor, positions: torch.Tensor, present: torch.Tensor,
                  either=None) -> torch.Tensor:
        """Eq. 9 on ``model_points [..., N, 3, 3]``, the hands either way where ``either`` (bool or
        ``[N]``; None: ``cues.hand_matching: either``), else as labelled."""
        cfg = self.config.cues
        either = self.hands_either if either is None else either
        args = (model_points, positions, present, cfg.sigma_d_mm, cfg.blob_depth_weight)
        if not torch.is_tensor(either):  # one labelling for all: compute only that one
            return log_p_distance_either_hands(*args) if either else log_p_distance_missing(*args)
        return torch.where(either, log_p_distance_either_hands(*args), log_p_distance_missing(*args))

    def cue_inputs(self, q: torch.Tensor, sampler, maps, positions: torch.Tensor, present: torch.Tensor,
                   torso: ShirtDepth | TorsoRows | None = None, pose=None) -> CueInputs:
        """What the cues need for particles ``q [N, D]``: ``sampler``'s edge points (and region
        samples when Eq. 3 is used), the model's face and hand points, and the frame's maps and
        blobs (``positions [3, 3]`` mm, ``present [3]``), and with the torso depth cue on and a
        measured ``torso``, the model torso point's depth (``pose``: the FK of ``q`` when the caller
        has it)."""
        pose = self.model(q) if pose is None else pose
        with_torso = self.use_torso and torso is not None
        measured, sigma = self.torso_terms(torso) if with_torso else (None, None)
        edges = sampler(pose.link_poses, with_normals=self.needs_normals)
        region_uv = None
        if self.needs_region:
            a, b, half = sampler.part_axes(pose.link_poses)
            region_uv = region_samples(a, b, half, n_along=8, n_across=3)
        return CueInputs(
            maps=maps.gradient, shirt=maps.shirt, edge_uv=edges.uv, edge_normal=edges.normal,
            edge_valid=edges.valid, region_uv=region_uv,
            model_points_mm=self.model.blob_points_from_links(pose.link_poses),
            blob_positions_mm=positions, blob_present=present,
            torso_depth_mm=self.torso_depth_from_links(pose.link_poses) if with_torso else None,
            torso_measured_mm=measured, torso_sigma_mm=sigma)

    def make(self, maps, blobs: BlobObservation, chunked: bool = True, torso: ShirtDepth | TorsoRows | None = None,
             facing: float | None = None, depth_mm: float | None = None):
        """The frame's ``q [N, D] -> log p(z|q) [N]``, closing over its maps and blobs
        (``chunked``: ``compute.chunk_particles`` at a time on the reference path,
        ``fast_chunk_points`` worth on the fast path; False for callers whose particle rows are
        tied to rows of the maps and blobs, as ``BatchTracker``'s) and the shirt band's measured
        depth ``torso`` (``cues.torso_depth``; ``TorsoRows`` for rows of particles tied to rows of
        measurements; None: no torso depth term) and the frame's facing
        evidence in [-1, 1] (``cues.facing_weight``; a float, or ``[N]`` for rows of particles tied
        to rows of evidence; None or 0: no facing term). Both paths read the edge points of
        ``depth_mm``'s level (``tracking.edge_levels``: the depth of the nearest key point of the
        last estimate; None, as the refinement passes: the densest)."""
        positions = blobs.positions_mm.to(self.device)
        present = blobs.present.to(self.device)
        if not self.facing_weight or facing is None or (not torch.is_tensor(facing) and not facing):
            facing = None
        either = self.hands_either_way(facing)
        skin = maps.skin.to(self.device) if self.head_skin_weight else None
        level = self.edge_levels.level(depth_mm)
        stages = self.fast_stages(maps.gradient, positions, present, torso, facing, either, skin, level) \
            if self.use_fast_path and maps.gradient.dim() == 4 else None

        def fast_fn(q: torch.Tensor) -> torch.Tensor:
            project, read, score = stages
            points, model = project(q)
            return score(q, read(points), model)

        def reference_fn(q: torch.Tensor) -> torch.Tensor:
            pose = self.model(q)
            inputs = self.cue_inputs(q, self.edge_levels.sampler(level), maps, positions, present, torso, pose)
            log_l = self.likelihood(inputs) + self.log_prior(q)
            if (torch.is_tensor(either) or either) and "eq9" in self.likelihood.terms:  # as labelled -> either way
                cfg = self.config.cues
                log_l = log_l + self.blob_term(inputs.model_points_mm, positions, present, either) - log_p_distance_missing(
                    inputs.model_points_mm, positions, present, cfg.sigma_d_mm, cfg.blob_depth_weight)
            if facing is not None:
                log_l = log_l + log_p_facing(self.facing_from_links(pose.link_poses), facing, self.facing_weight)
            if skin is not None:
                T = pose.link_poses[:, self.head_link]
                log_l = log_l + self.head_skin(skin, T[:, :3, :3], T[:, :3, 3])
            return log_l

        def log_likelihood(q: torch.Tensor) -> torch.Tensor:
            # the fast path computes no gradients: q that needs them (refinement) takes the reference
            fast = stages is not None and not (q.requires_grad and torch.is_grad_enabled())
            fn = fast_fn if fast else reference_fn
            chunk = (self.fast_chunk(level) if fast else self.config.compute.chunk_particles) if chunked else 0
            parts = split_particles(q, chunk)
            return fn(q) if len(parts) == 1 else torch.cat([fn(part) for part in parts])

        return log_likelihood

    def fast_chunk(self, level: int = 0) -> int:
        """Particles per fast-path likelihood call at edge level ``level`` (``compute.fast_chunk_points``; 0: all)."""
        budget = self.config.compute.fast_chunk_points
        points = self.edge_levels.sampler(level).num_points
        return 0 if budget == 0 else max(1, budget // (len(self.rig.cameras) * points))

    def fast_stages(self, gradient: torch.Tensor, positions: torch.Tensor, present: torch.Tensor,
                    torso: ShirtDepth | TorsoRows | None = None, facing: float | None = None, either=None, skin=None,
                    level: int = 0):
        """``make``'s fast path for Eq. 2 / Eq. 6 and Eq. 9 (``FAST_PATH_TERMS``) and the torso
        depth cue, one chunk ``q [n, D]`` at a time, in its three stages (``scripts/benchmark.py``
        times them apart): ``project(q) -> (GridPoints | None, model)`` (FK and edge points;
        ``model``: (face and hand points ``[n, 3, 3]`` | None, torso point depth ``[n]`` | None)),
        ``read(points) -> EdgeSums | None`` (the map reads), ``score(q, sums, model) -> [n]``
        (Eq. 2 / 6, Eq. 9, the torso depth cue, the facing and head-skin cues (``skin [C, 1, H, W]``
        or None: off), the upright prior), with edge level ``level``'s points. The particles stay
        particle-last from the FK to the map reads (no ``[N, L, 4, 4]`` poses, no
        ``[N, C, P, 2]`` pixels, no boolean masks); ``gradient [C, 1, H, W]``. No gradients
        (see ``EdgeGrid``)."""
        cfg, terms = self.config.cues, self.likelihood.terms
        ones = torch.ones_like(gradient)
        squares = "eq2" in terms
        edge_term = log_p_edge_ssd_grid if squares else log_p_edge_sad_grid
        use_edges, use_blobs = bool(terms & {"eq2", "eq6"}), "eq9" in terms
        use_torso = self.use_torso and torso is not None
        torso_measured, torso_sigma = self.torso_terms(torso) if use_torso else (None, None)
        grid_fn = self.edge_levels.grid_fn(level)

        def project(q: torch.Tensor):
            frames = self.frames_fn(q)
            return (grid_fn(frames) if use_edges else None,
                    (self.model.blob_points_from_frames(frames) if use_blobs else None,
                     self.torso_depth_from_frames(frames) if use_torso else None,
                     self.facing_from_frames(frames) if facing is not None else None,
                     frames[self.model.fused_fk.out_index[self.head_link]] if skin is not None else None))

        def read(points):
            if points is None:
                return None
            return read_edge_sums(gradient, points.grids, cfg.sample_mode, ones, points.inside,
                                  points.num_points, squares=squares)

        def score(q: torch.Tensor, sums, model) -> torch.Tensor:
            model_points, torso_depth, face_dir, head = model
            log_l = self.log_prior(q)
            if sums is not None:
                log_l = log_l + edge_term(sums, cfg.sigma_g, cfg.per_camera)
            if model_points is not None:
                log_l = log_l + self.blob_term(model_points, positions, present, either)
            if torso_depth is not None:
                log_l = log_l + log_p_torso_depth(torso_depth, torso_measured, torso_sigma, cfg.torso_outlier_nats)
            if face_dir is not None:
                log_l = log_l + log_p_facing(face_dir, facing, self.facing_weight)
            if head is not None:  # [3, 4, n] particle last
                log_l = log_l + self.head_skin(skin, head[:, :3].permute(2, 0, 1), head[:, 3].T)
            return log_l

        return project, read, score

    def make_partition_factors(self, maps, blobs: BlobObservation, torso: ShirtDepth | None = None):
        """Per-partition log-factors whose sum is the frame's log-likelihood (up to validity
        counts): each factor applies the configured cues to its parts' edge points and its blob,
        with the sigmas rescaled so that the per-point and per-blob weights equal the full
        likelihood's (Eq. 6 is a mean over points, Eq. 9 a mean over the present blobs); the
        torso depth cue (``torso``) in the root's factor only."""
        cfg = self.config.cues
        positions = blobs.positions_mm.to(self.device)
        present = blobs.present.to(self.device)
        n_present = max(1, int(blobs.present.sum()))
        factors = []
        for cols, sampler, row, share in self.partitions:
            scale = share ** -0.5
            cfg_k = dataclasses.replace(cfg, sigma_g=cfg.sigma_g * scale, sigma_r=cfg.sigma_r * scale,
                                        sigma_search_px=cfg.sigma_search_px * scale,
                                        sigma_d_mm=cfg.sigma_d_mm * n_present ** 0.5)
            present_k = torch.zeros_like(present)
            present_k[row] = present[row]

            def factor(q, sampler=sampler, cfg_k=cfg_k, present_k=present_k, row=row):
                inputs = self.cue_inputs(q, sampler, maps, positions, present_k, torso if row == 0 else None)
                log_l = evaluate_log_likelihood(cfg_k, self.likelihood.terms, inputs)
                return log_l + self.log_prior(q) if row == 0 else log_l  # the root's stage

            factors.append((cols, factor))
        return factors

    def score(self, q: torch.Tensor, maps, blobs: BlobObservation) -> tuple[float, float, float, float]:
        """(confidence, edge_score, blob_error_mm, shirt_support) of one configuration ``q [D]``.

        ``shirt_support``: the shirt mask read ``tracker.confidence_offset_px`` to either side of
        each of its silhouette edge points along the edge normal, the mean absolute difference
        of the two reads over the valid points, the smaller of the cameras' (in [0, 1]; noise, a
        bare wall or a shirt-coloured area read about 0). ``edge_score``: the mean
        spread-gradient value under its edges. The confidence is the shirt support times
        exp(-d^2 / 2 sigma^2) for the mean distance d of its face and hands from the blobs seen
        (``tracker.confidence_blob_sigma_mm``; with ``cues.hand_matching: either`` the smaller of
        the hands as labelled and exchanged), or times ``tracker.confidence_no_blob_factor``
        when no blob is seen."""
        t = self.config.tracker
        pose = self.model(q[None])
        edges = self.sampler(pose.link_poses, with_normals=True)
        valid = edges.valid.to(maps.gradient.dtype)  # [1, C, P]
        g = sample_map(maps.gradient, edges.uv)
        edge_score = float((g * valid).sum() / valid.sum().clamp(min=1))
        offset = t.confidence_offset_px * edges.normal
        flip = (sample_map(maps.shirt, edges.uv + offset) - sample_map(maps.shirt, edges.uv - offset)).abs()
        per_camera = torch.where(edges.valid, flip, 0.0).sum(-1) / valid.sum(-1).clamp(min=1)  # [1, C]
        shirt_support = float(per_camera.min())
        present = blobs.present.to(self.device)
        if bool(present.any()):
            d = torch.linalg.norm(self.model.blob_points_from_links(pose.link_poses)[0] - blobs.positions_mm.to(self.device), dim=-1)
            blob_error = float(d[present].mean())
            if self.hands_either:  # the hands labelled as they fit the estimate (cues.hand_matching)
                swap = [0, 2, 1]
                d_swapped = torch.linalg.norm(self.model.blob_points_from_links(pose.link_poses)[0]
                                              - blobs.positions_mm.to(self.device)[swap], dim=-1)
                blob_error = min(blob_error, float(d_swapped[present[swap]].mean()))
            blob_term = math.exp(-0.5 * (blob_error / t.confidence_blob_sigma_mm) ** 2)
        else:
            blob_error, blob_term = float("nan"), t.confidence_no_blob_factor
        return shirt_support * blob_term, edge_score, blob_error, shirt_support
