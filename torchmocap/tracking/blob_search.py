"""The tracker's blob search: this frame's face and hands, near the last estimate or over the image.

``BlobSearch(config, model, rig).find(maps, shirt, state)`` returns the frame's
``BlobObservation`` (rows: face, left hand, right hand). With ``blob_search.local_search`` off
it is the paper's global search and labelling (``blobs.BlobDetector``) every frame; on, once
the cloud has settled each blob is searched near the last estimate's face and hand, with the
global search as a fallback for the rows missed there, and the face just above the shirt at a
(re-)initialisation. Settings: ``TrackConfig.blobs`` (detection, matching) and
``TrackConfig.blob_search`` (this module's rules).
"""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
import torch

from torchmocap.blobs import (BlobDetector, BlobObservation, ShirtAnchor, SkinBackground, assign_nearest,
                              attached_to_shirt, local_blobs, matched_blobs, split_bare_arms)
from torchmocap.body import BodyModel
from torchmocap.tracking.config import TrackConfig

__all__ = ["BlobSearch", "merge_blobs"]


def merge_blobs(first: BlobObservation, second: BlobObservation) -> BlobObservation:
    """Rows of ``first`` where present, else those of ``second``."""
    use = first.present
    pick = lambda a, b: torch.where(use.view(-1, *([1] * (a.dim() - 1))), a, b)  # noqa: E731
    return BlobObservation(pick(first.positions_mm, second.positions_mm), first.present | second.present,
                           pick(first.centroids_px, second.centroids_px), pick(first.areas_px, second.areas_px))


class BlobSearch:
    """Finds each frame's face and hand blobs for one sequence.

    Args:
        config: the whole configuration (``blobs``, ``blob_search``).
        model: the body model (its face and hand points predict where the blobs are).
        rig: the stereo rig.

    Holds the one piece of state that lives across frames apart from the track: the learned
    skin-coloured background (``blob_search.skin_background``).
    """

    def __init__(self, config: TrackConfig, model: BodyModel, rig):
        self.config, self.model, self.rig = config, model, rig
        self.settings = config.blob_search
        self.detector = BlobDetector(config.blobs, rig)
        self.skin_background = SkinBackground() if self.settings.skin_background else None
        s = model.subject
        # radii (mm) of the skin regions the blobs are: face (smaller than the head: hair), hands
        self.radii_mm = (s.face_radius_ratio * s.head_radius, s.hand_radius, s.hand_radius)
        self.focal_px = float(rig.left.K[0, 0])

    def predicted_points(self, estimate: torch.Tensor | None) -> torch.Tensor | None:
        """``[3, 3]`` the face and hand points (CPU) of ``estimate [D]``, or None without one."""
        if estimate is None:
            return None
        device = self.model.lower.device
        poses = self.model.link_poses(estimate[None].to(device))
        return self.model.blob_points_from_links(poses)[0].cpu()

    def find(self, maps, shirt: ShirtAnchor | None, last_estimate: torch.Tensor | None,
             last_blobs: BlobObservation | None, settled: bool) -> BlobObservation:
        """The frame's face and hand blobs (``search``), each dropped unless it touches the shirt
        when ``blob_search.attached_to_shirt`` (``blobs.attached_to_shirt``).

        Args:
            maps: this sequence's ``ImageMaps`` (``[C, 1, H, W]`` each).
            shirt: the shirt region seen in both images, at a (re-)initialisation; else None.
            last_estimate: ``[D]`` the last frame's estimate (None before one exists).
            last_blobs: the last frame's blobs (the global labelling's predictions).
            settled: whether the cloud has settled (``blob_search.settle_frames`` frames since the
                last (re-)initialisation).
        """
        body = maps.shirt
        b = self.config.blobs
        if b.hands_at_arm_ends:  # bare arms cut down to their hands; the cut parts are body
            hands, bare_arms = split_bare_arms(maps.skin, maps.shirt, b.arm_min_elongation, b.hand_length_widths,
                                               b.arm_shirt_gap_px, b.min_area_px, b.arm_min_torso_lengths)
            maps = replace(maps, skin=hands)
            body = torch.maximum(maps.shirt, bare_arms)
        first_near = body if self.settings.attached_to_shirt and self.settings.body_candidates_first else None
        blobs = self.search(maps, shirt, last_estimate, last_blobs, settled, first_near)
        if self.settings.attached_to_shirt:
            blobs = attached_to_shirt(blobs, body, self.radii_mm, self.focal_px,
                                      factor=self.settings.attached_radii)
        return blobs

    def near_body(self, body: torch.Tensor | None) -> np.ndarray | None:
        """``[C, H, W]`` bool: the pixels within ``blobs.arm_shirt_gap_px`` (in both axes) of the
        body masks ``body [C, 1, H, W]`` (``blob_search.body_candidates_first``); None for None."""
        if body is None:
            return None
        side = 2 * self.config.blobs.arm_shirt_gap_px + 1
        kernel = np.ones((side, side), dtype=np.uint8)
        masks = (body[:, 0].detach().cpu().numpy() > 0.5).astype(np.uint8)
        return np.stack([cv2.dilate(m, kernel) > 0 for m in masks])

    def search(self, maps, shirt, last_estimate, last_blobs, settled: bool,
               first_near: torch.Tensor | None = None) -> BlobObservation:
        """The frame's face and hand blob candidates (see the module docstring); ``first_near``
        (``[C, 1, H, W]`` body masks): the whole-image search takes the skin regions near them
        first (``near_body``, computed only when that search runs)."""
        st = self.settings
        skin = maps.skin.cpu()
        predicted = self.predicted_points(last_estimate)
        if self.skin_background is not None:
            keep_out = None if predicted is None else self._blob_discs(predicted, skin.shape[-2:])
            skin = self.skin_background.update(skin, keep_out)
        if st.local_search and settled:
            local = self._local_blobs(skin, predicted, area_factor=st.area_factor)
            if bool(local.present.all()):
                return local
            first = self.near_body(first_near)
            return merge_blobs(local, self._fallback_blobs(skin, predicted, local, last_estimate, first))
        blobs = self.detector(skin, last_blobs, None, self.near_body(first_near))
        if st.local_search and shirt is not None:  # the face just above the shirt's top
            s = self.model.subject
            face = self.model.spec.blob_points[0].offset(s)  # head frame: x forward, z up
            guess = shirt.top_mm + torch.tensor([0.0, -(face[2] - st.init_neck_below_shirt_top * s.torso_length),
                                                 -face[0]])
            predicted = torch.zeros(3, 3)
            predicted[0] = guess
            head = self._local_blobs(skin, predicted, active=torch.tensor([True, False, False]),
                                     window_factor=st.init_face_window_factor)
            # hands from the global search only within arm's reach of the shirt's shoulders
            reach = s.arm_reach + st.init_hand_reach_margin_mm
            shoulders = shirt.top_mm[None] + torch.tensor([[s.shoulder_width / 2, 0.0, 0.0],
                                                           [-s.shoulder_width / 2, 0.0, 0.0]])
            near = torch.cdist(blobs.positions_mm[1:], shoulders).min(-1).values < reach
            keep = torch.cat((torch.tensor([False]), near))
            blobs = merge_blobs(head, blobs.only(keep))
        return blobs

    def _local_blobs(self, skin: torch.Tensor, predicted: torch.Tensor, **options) -> BlobObservation:
        """``blobs.local_blobs`` around ``predicted [3, 3]`` with the configured blob settings
        (``options``: its per-call arguments)."""
        b = self.config.blobs
        return local_blobs(skin, self.rig, predicted, self.radii_mm, max_epipolar_px=b.max_epipolar_px,
                           row_edges=b.row_edge_disparity, drop_border_blobs=b.drop_border_blobs,
                           host_rig=self.detector.rig, **options)

    def _blob_discs(self, points_mm: torch.Tensor, size) -> torch.Tensor:
        """``[C, 1, H, W]`` bool: discs of ``blob_search.keep_out_radii`` projected radii around
        ``points_mm [3, 3]``."""
        H, W = size
        uv, z = self.rig.project_with_depth(points_mm.to(torch.float64))  # [3, C, 2], [3, C]
        r = torch.tensor(self.radii_mm, dtype=torch.float64)[:, None] * self.focal_px / z.clamp(min=100.0)
        limit2 = ((self.settings.keep_out_radii * r) ** 2).cpu().numpy()  # [3, C] px^2
        uv = uv.cpu().numpy()
        out = np.zeros((uv.shape[1], 1, H, W), dtype=bool)
        for k, c in np.ndindex(limit2.shape):  # six discs; each filled only inside its bounding box
            (cu, cv_), reach = uv[k, c], np.sqrt(limit2[k, c])
            if not np.isfinite([cu, cv_, reach]).all():
                continue  # no pixel lies within a non-finite disc (the comparison is False)
            u0, u1 = max(0, int(np.floor(cu - reach)) - 1), min(W, int(np.ceil(cu + reach)) + 2)
            v0, v1 = max(0, int(np.floor(cv_ - reach)) - 1), min(H, int(np.ceil(cv_ + reach)) + 2)
            if u0 >= u1 or v0 >= v1:
                continue
            u = np.arange(u0, u1, dtype=np.float64)[None, :]
            v = np.arange(v0, v1, dtype=np.float64)[:, None]
            out[c, 0, v0:v1, u0:u1] |= (u - cu) ** 2 + (v - cv_) ** 2 < limit2[k, c]
        return torch.from_numpy(out)

    def _fallback_blobs(self, skin: torch.Tensor, predicted: torch.Tensor, local: BlobObservation,
                        last_estimate: torch.Tensor, first: np.ndarray | None = None) -> BlobObservation:
        """The rows the local search missed, from every blob matched over the whole image.

        A missing row may take a matched blob (``blobs.assign_nearest``: the most rows, then the
        nearest to their predictions) that is plausible for it: the face within
        ``blob_search.gate_mm`` of its prediction; a hand within arm's reach (+
        ``fallback_reach_margin_mm``) of the estimate's shoulder on its side and not where the
        face should be (``hand_face_gap_mm``). The hands are gated by reach, not by their
        predictions, so that a hand blob can pull a wrongly folded arm back. No row takes a blob
        near one the local search has found (``taken_distance_mm``, ``taken_pixels_px``).
        """
        st, s = self.settings, self.model.subject
        blobs = matched_blobs(skin, self.detector.rig, self.config.blobs, first)
        if len(blobs) == 0:
            return BlobObservation.missing()
        X = blobs.positions_mm.to(torch.float32)
        kp = self.model.keypoints(last_estimate[None].to(self.model.lower.device))[0].cpu()
        names = self.model.keypoint_names
        anchors = torch.stack((predicted[0], kp[names.index("left_shoulder")], kp[names.index("right_shoulder")]))
        reach = s.arm_reach + st.fallback_reach_margin_mm
        limits = torch.tensor([st.gate_mm, reach, reach])
        allowed = torch.cdist(anchors, X) <= limits[:, None]  # [3, K]
        allowed[1:] &= torch.linalg.norm(X - predicted[0], dim=-1) >= st.hand_face_gap_mm
        # taken: a blob near one the local search found, in 3D or in either image (the same
        # region, matched to another partner in the other image: elsewhere in depth)
        pixel_gap = (blobs.centroids_px[:, None].float() - local.centroids_px[None]).norm(dim=-1).amin(-1)  # [K, 3]
        near = (torch.cdist(X, local.positions_mm) < st.taken_distance_mm) | (pixel_gap < st.taken_pixels_px)
        taken = (near & local.present[None, :]).any(-1)  # [K]
        allowed &= ~taken[None, :] & ~local.present[:, None]
        return blobs.labelled(assign_nearest(X, predicted, allowed))
