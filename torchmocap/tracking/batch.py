"""Batched tracking: S sequences (or S seeds of one sequence) in one particle filter, ``q[S, N, D]``.

``BatchTracker(trackers)`` drives S :class:`~torchmocap.tracking.tracker.Tracker` objects in lock step,
through the same per-sequence phases as ``Tracker.step`` (``perceive``, ``start_if_needed``,
``filter_step``, ``conclude``). Each keeps its own ``TrackState`` (particles, last blobs, last
estimate, initialisation and loss bookkeeping) and its generator for the initial particles;
the particle work of a frame is one batched call over all S * N particles:

- imaging: the S stereo pairs go through the image line as one batch ``[S * 2, 3, H, W]``;
- filter: resampling and propagation on ``[S, N, D]`` (the filters are row-wise already), FK and
  silhouette edges on the flattened ``[S * N, D]``, the cues read the per-sequence maps
  ``[S, C, 1, H, W]`` through ``cues.sample_map``'s grouped form (block s of the S * N rows
  reads map set s) and the per-particle rows of the blobs. The likelihood is the lead tracker's
  own ``likelihood.make``, unchanged: it only ever sees ``q[S * n, D]`` (n = N, or a chunk of N
  when S * N exceeds ``chunk_particles``).

Only blob search, scoring and the bookkeeping loop over S (host work per sequence).

Batching constraints. The body model bakes the subject's measurements into the FK constants and
the number of edge points per part, and the edge sampler bakes in the calibration, so the S
trackers must share subject, rig, fps and configuration (all but ``tracker.seed``):
:func:`batch_key` says which trackers can share a batch (the S seeds of one sequence always
can). Rows in different phases (searching after a (re-)initialisation with the annealed
``init_filter`` versus tracking with the plain filter) are stepped as two batched calls in
that frame. A batched call reads the edges at the edge level of its nearest row
(``body.adaptive_edge_spacing``) and weighs each row by its own torso band (``TorsoRows``).
Partitioned sampling is not batched (its per-partition sigmas depend on each sequence's
number of present blobs).

Randomness: row s draws its initial particles from tracker s's generator; the filter steps use
the lead tracker's (tracker 0's) generator for the whole batch. So with S = 1 a BatchTracker
reproduces ``Tracker.step`` (the tests check it); with S > 1 a row's particles depend on the
batch it ran in, and runs agree with serial ones statistically, not bit for bit.
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Sequence

import numpy as np
import torch

from torchmocap.blobs import BlobObservation
from torchmocap.filters import StepResult
from torchmocap.imaging import ImageMaps
from torchmocap.schema import ConfigError
from torchmocap.tracking.likelihood import TorsoRows
from torchmocap.tracking.tracker import STAGES, FrameResult, Tracker
from torchmocap.tracking.turn_proposal import chain

__all__ = ["BatchTracker", "batch_key"]

Pair = tuple[np.ndarray | None, np.ndarray | None]


def batch_key(tracker: Tracker) -> tuple:
    """A hashable key: trackers with equal keys can share one batch.

    Equal configuration except ``tracker.seed``, equal subject measurements, calibration
    (intrinsics, distortion, extrinsics, image size) and fps.
    """
    cfg = tracker.config
    cfg = dataclasses.replace(cfg, tracker=dataclasses.replace(cfg.tracker, seed=0))
    rig = tuple(
        (cam.width, cam.height, *(round(float(v), 9) for t in (cam.K, cam.dist, cam.R_cam_world, cam.t_cam_world_mm)
                                  for v in t.reshape(-1).tolist()))
        for cam in tracker.rig.cameras
    )
    return (repr(cfg), dataclasses.astuple(tracker.model.subject), rig, round(tracker.fps, 9))


class BatchTracker:
    """S trackers stepped as one batched particle filter.

    Args:
        trackers: S >= 1 :class:`Tracker` objects with equal :func:`batch_key` (e.g. one per
            sequence or per seed, built with the configuration's ``tracker.seed`` set per run).
        chunk_particles: most particles (of all rows together) per likelihood call. Larger
            batches are evaluated in chunks along N, every chunk covering all rows: fresh
            allocations above ~32 MB page-fault on every call on these machines, and one call
            on 6 x 500 particles (~45 MB of edge points) ran 1.3-1.7x slower than 6 calls on
            500 or 5 calls on 6 x 100.

    ``step(pairs, index)`` takes one frame of every sequence and returns S results.

    Attributes:
        q: ``[S, N, D]`` the particles (None before the first frame).
        log_w: ``[S, N]`` their log-weights (rows just (re-)initialised: 0, uniform).
        timings_ms: the last frame's batch totals per stage (``imaging``, ``blobs``,
            ``filter``, ``estimate``); each FrameResult carries its share (total / active rows).
    """

    def __init__(self, trackers: Sequence[Tracker], chunk_particles: int = 1024):
        self.trackers = list(trackers)
        if chunk_particles < 1:
            raise ValueError(f"chunk_particles must be >= 1, got {chunk_particles}")
        self.chunk_particles = int(chunk_particles)
        if not self.trackers:
            raise ValueError("BatchTracker needs at least one tracker")
        keys = [batch_key(t) for t in self.trackers]
        if any(k != keys[0] for k in keys[1:]):
            raise ConfigError("BatchTracker: the trackers differ in configuration, subject, calibration or fps "
                              "(only tracker.seed may differ); group them with batch_key()")
        lead = self.trackers[0]
        if lead.likelihood.partitions is not None:
            raise ConfigError("BatchTracker does not batch partitioned sampling (tracker.partitioned); "
                              "evaluate such configurations serially")
        self.lead = lead
        self.S = len(self.trackers)
        self.N = lead.N
        self.D = lead.model.D
        self.device = lead.device
        self.generator = lead.generator
        self.q: torch.Tensor | None = None
        self.log_w: torch.Tensor | None = None
        self.timings_ms: dict[str, float] = {}
        for trk in self.trackers:
            trk.reset()

    # ------------------------------------------------------------------ helpers
    def _sync_rows(self, rows: list[int]) -> None:
        """Point each row's track state at its slice of the batch state (``q [N, D]``,
        ``log_w [N]``), so that the per-sequence phases see the state they expect."""
        for s in rows:
            state = self.trackers[s].state
            state.q, state.log_w = self.q[s], self.log_w[s]

    def _image_maps(self, rows: list[int], pairs: Sequence[Pair | None]) -> ImageMaps:
        """The image line of every active row: rows whose trackers' image lines agree (colour
        intervals, backend) go through it as one batch ``[G * C, 3, H, W]``. Returns maps
        ``[A, C, 1, H, W]`` in the order of ``rows``."""
        groups: dict = {}
        for a, s in enumerate(rows):
            trk = self.trackers[s]
            groups.setdefault((trk.image_line.backend, trk.image_line.config), []).append(a)
        parts: list = [None] * len(rows)
        for members in groups.values():
            trk = self.trackers[rows[members[0]]]
            images = np.stack([img for a in members for img in pairs[rows[a]]])  # [G * C, H, W, 3] uint8 RGB
            flat = trk.image_maps(images)
            G = len(members)
            C = flat.gradient.shape[0] // G
            split = [m.to(self.device).reshape(G, C, *m.shape[1:]) for m in (flat.gradient, flat.shirt, flat.skin)]
            for g, a in enumerate(members):
                parts[a] = [m[g] for m in split]
        if len(groups) == 1:
            return ImageMaps(*split)
        return ImageMaps(*(torch.stack([p[k] for p in parts]) for k in range(3)))

    def _filter_rows(self, rows: list[int], searching: bool, maps: ImageMaps, blobs: list[BlobObservation],
                     torsos: list | None = None) -> StepResult:
        """One batched filter step of ``rows`` (all in the same phase); maps ``[G, C, 1, H, W]``,
        blobs and the measured torso bands (``Tracker.measure_torso``, None each when unused) in
        the order of ``rows``."""
        lead, N, D = self.lead, self.N, self.D
        G = len(rows)
        whole = G == self.S
        index = None if whole else torch.tensor(rows, device=self.device)
        q = self.q if whole else self.q[index]
        fresh = [self.trackers[s].state.log_w is None for s in rows]  # just (re-)initialised
        if all(fresh):
            log_w = None
        else:
            log_w = self.log_w if whole else self.log_w[index]
            if any(fresh):
                # rows just initialised resample from uniform weights: systematic resampling
                # then picks every particle once (the Tracker skips resampling there)
                log_w = torch.where(torch.tensor(fresh, device=self.device)[:, None],
                                    torch.zeros((), device=self.device), log_w)
        pos = torch.stack([b.positions_mm for b in blobs]).to(self.device)  # [G, 3, 3]
        present = torch.stack([b.present for b in blobs]).to(self.device)  # [G, 3]
        fns: dict[int, object] = {}
        depths = [self.trackers[s].state.edge_depth_mm(searching) for s in rows]  # the nearest row's edge level
        depth = None if any(d is None for d in depths) else min(depths)
        torso = None  # [G] each row's measured torso depth and sigma (cues.torso_depth; sigma inf: none)
        if lead.likelihood.use_torso and torsos is not None and any(t is not None for t in torsos):
            torso = (torch.tensor([0.0 if t is None else t.depth_mm for t in torsos], device=self.device),
                     torch.tensor([math.inf if t is None else lead.likelihood.torso_sigma_mm(t) for t in torsos],
                                  device=self.device))
        facing = None  # [G] each row's facing evidence (cues.facing_weight, tracking.facing_evidence)
        if lead.config.cues.facing_weight:
            evidence = [self.trackers[s].facing(ImageMaps(maps.gradient[g], maps.shirt[g], maps.skin[g]), blobs[g])
                        for g, s in enumerate(rows)]
            facing = torch.tensor([e or 0.0 for e in evidence], device=self.device)

        def flat_fn(n: int):
            """The lead tracker's likelihood for ``q [G * n, D]`` (n particles of each row): the
            maps are grouped per row, the blobs repeated per particle ([G * n, 3, 3], [G * n, 3])."""
            if n not in fns:
                rows_blobs = BlobObservation(pos[:, None].expand(G, n, 3, 3).reshape(G * n, 3, 3),
                                             present[:, None].expand(G, n, 3).reshape(G * n, 3),
                                             torch.zeros(0), torch.zeros(0))
                rows_facing = None if facing is None else facing[:, None].expand(G, n).reshape(G * n)
                # chunked per row here
                rows_torso = None if torso is None else TorsoRows(*(v[:, None].expand(G, n).reshape(G * n) for v in torso))
                fns[n] = lead.likelihood.make(maps, rows_blobs, chunked=False, facing=rows_facing, depth_mm=depth,
                                              torso=rows_torso)
            return fns[n]

        step = max(1, self.chunk_particles // G)

        def log_likelihood(qb: torch.Tensor) -> torch.Tensor:  # [G, N, D] -> [G, N]
            if step >= N:
                return flat_fn(N)(qb.reshape(-1, D)).reshape(G, N)
            # chunks of the particles of all rows together (each chunk one batched call)
            return torch.cat([flat_fn(c.shape[1])(c.reshape(-1, D)).reshape(G, -1)
                              for c in qb.split(step, dim=1)], dim=1)

        propose = None
        if lead.hand_proposal is not None:  # each row's arms toward its own hand blobs
            rows_blobs = BlobObservation(pos, present, torch.zeros(0), torch.zeros(0))
            # the hands either way (bool, or [G] per row): each particle's arms onto the blobs that fit it
            propose = lead.hand_proposal.for_blobs(rows_blobs, self.generator, lead.likelihood.hands_either_way(facing))
        if lead.root_proposal is not None and torsos is not None and any(t is not None for t in torsos):
            propose = self._root_then(propose, torsos)
        if lead.turn_proposal is not None:  # first, some particles to their depth mirror
            propose = chain(lead.turn_proposal.for_frame(self.generator), propose)
        amp = None
        if not searching and lead.config.tracker.adaptive_noise_mm > 0:  # [G, 1, D]: each row's arms by its blobs
            amp = torch.stack([torch.as_tensor(self.trackers[s].adaptive_amplification(b), dtype=q.dtype,
                                               device=self.device).expand(D) for s, b in zip(rows, blobs)])[:, None]
        result = lead.filter_step(q, log_w, log_likelihood, propose, searching, amplification=amp)
        if whole:
            self.q, self.log_w = result.q, result.log_w
        else:
            self.q[index] = result.q
            self.log_w[index] = result.log_w
        self._sync_rows(rows)
        return result

    def _root_then(self, hands, torsos: list):
        """``propose`` of the rows: each row's roots moved onto its own measured torso band
        (``RootProposal``, rows without a measurement keep theirs), then ``hands`` (or None)."""
        lead = self.lead
        nan = torch.full((3,), float("nan"))
        centre = torch.stack([nan if t is None else t.centre_mm.float().cpu() for t in torsos]).to(self.device)  # [G, 3]
        sigma = torch.tensor([1.0 if t is None else lead.likelihood.torso_sigma_mm(t) for t in torsos],
                             device=self.device)  # [G]
        valid = torch.isfinite(centre).all(-1)[:, None, None]  # [G, 1, 1]

        def propose(q):  # [G, N, D]
            moved = torch.where(valid, lead.root_proposal(q, centre.nan_to_num(), sigma, self.generator), q)
            return moved if hands is None else hands(moved)
        return propose

    # --------------------------------------------------------------------- step
    def step(self, pairs: Sequence[Pair | None], index: int = 0, time_s: float | None = None) -> list[FrameResult | None]:
        """Track one frame of every sequence.

        Args:
            pairs: S entries: ``(left, right)`` uint8 RGB ``[H, W, 3]`` images; ``(None, None)``
                for a frame that could not be read (kept estimate, state ``missing``); or None
                for a sequence that has ended (no result, its particles rest).
            index: the frame number; time_s: its time (default index / fps).
        Returns:
            S entries: a :class:`FrameResult` per sequence (None where ``pairs`` had None).
        """
        if len(pairs) != self.S:
            raise ValueError(f"step needs {self.S} entries (one per sequence), got {len(pairs)}")
        lead, cfg = self.lead, self.lead.config
        time_s = index / lead.fps if time_s is None else time_s
        out: list[FrameResult | None] = [None] * self.S
        rows = []
        for s, pair in enumerate(pairs):
            if pair is None:
                continue
            if pair[0] is None or pair[1] is None:
                out[s] = self.trackers[s].missing_result(index, time_s)
            elif not self.trackers[s].learn_colors_once(*pair):  # as Tracker.step: colours not found yet
                out[s] = self.trackers[s].no_estimate(index, time_s, "searching", self.trackers[s].color_note)
            else:
                rows.append(s)
        timings = {k: 0.0 for k in STAGES}
        if not rows:
            self.timings_ms = timings
            return out
        A = len(rows)
        t0 = time.perf_counter()
        maps = self._image_maps(rows, pairs)  # [A, C, 1, H, W] each
        t1 = time.perf_counter()
        timings["imaging"] = (t1 - t0) * 1e3

        frame_maps = [ImageMaps(maps.gradient[a], maps.shirt[a], maps.skin[a]) for a in range(A)]  # [C, 1, H, W]
        blobs, shirts, torsos = {}, {}, {}
        for a, s in enumerate(rows):  # the phases of Tracker.step, per sequence
            blobs[s], shirts[s] = self.trackers[s].perceive(frame_maps[a])
            torsos[s] = self.trackers[s].measure_torso(frame_maps[a])
        t2 = time.perf_counter()
        timings["blobs"] = (t2 - t1) * 1e3

        if self.q is None:
            self.q = torch.empty(self.S, self.N, self.D, device=self.device)
            self.log_w = torch.zeros(self.S, self.N, device=self.device)
        keep = []
        for a, s in enumerate(rows):
            trk = self.trackers[s]
            fresh = trk.start_if_needed(blobs[s], shirts[s])
            if fresh is not None:  # (re-)initialised: the row's slice of the batch holds its cloud
                self.q[s] = fresh
                trk.state.q = self.q[s]
            if trk.state.starting:  # no person to start on: no estimate, the row rests
                out[s] = trk.no_estimate(index, time_s, "searching", trk.why_not_started(blobs[s], shirts[s]), blobs[s])
            else:
                keep.append(a)
        if len(keep) < A:
            rows, frame_maps = [rows[a] for a in keep], [frame_maps[a] for a in keep]
            idx = torch.tensor(keep, dtype=torch.long, device=maps.gradient.device)
            maps = ImageMaps(maps.gradient[idx], maps.shirt[idx], maps.skin[idx])
            A = len(rows)
            if not rows:
                self.timings_ms = timings
                return out
        searching = {s: self.trackers[s].state.searching(cfg) for s in rows}
        estimates = {}
        for phase in (True, False):
            group = [s for s in rows if searching[s] == phase]
            if not group:
                continue
            pos = [rows.index(s) for s in group]
            sel = slice(None) if len(group) == A else torch.tensor(pos, device=maps.gradient.device)
            group_maps = ImageMaps(maps.gradient[sel], maps.shirt[sel], maps.skin[sel])
            result = self._filter_rows(group, phase, group_maps, [blobs[s] for s in group], [torsos[s] for s in group])
            for g, s in enumerate(group):
                estimates[s] = result.estimate[g]
        if self.device.type == "cuda":
            torch.cuda.synchronize()
        t3 = time.perf_counter()
        timings["filter"] = (t3 - t2) * 1e3

        done = [(s, self.trackers[s].conclude(index, time_s, estimates[s].detach(), frame_maps[a], blobs[s],
                                              searching[s], {}))
                for a, s in enumerate(rows)]
        timings["estimate"] = (time.perf_counter() - t3) * 1e3
        self.timings_ms = timings
        share = {k: v / A for k, v in timings.items()}
        for s, r in done:
            r.timings_ms = dict(share)
            out[s] = r
        return out
