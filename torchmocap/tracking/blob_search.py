"""The tracker's blob search: the face and hands near the last estimate, else from the global one.

``TrackerBlobs`` is mixed into ``Tracker`` (it uses the tracker's model, rig, config and
last estimate); split out of ``tracker.py`` along the seam between "where this frame's face
and hands are" and "how frames are tracked".
"""

from __future__ import annotations

import torch

from torchmocap.blobs import BlobObservation, ShirtAnchor, assign_nearest, attached_to_shirt, local_blobs, matched_blobs

__all__ = ["TrackerBlobs", "merge_blobs"]


def merge_blobs(first: BlobObservation, second: BlobObservation) -> BlobObservation:
    """Rows of ``first`` where present, else those of ``second``."""
    use = first.present
    pick = lambda a, b: torch.where(use.view(-1, *([1] * (a.dim() - 1))), a, b)  # noqa: E731
    return BlobObservation(pick(first.positions_mm, second.positions_mm), first.present | second.present,
                           pick(first.centroids_px, second.centroids_px), pick(first.areas_px, second.areas_px))


class TrackerBlobs:
    """Blob-search methods of ``Tracker`` (a mixin: ``Tracker.__init__`` sets what they use)."""

    def _predicted_blob_points(self) -> torch.Tensor | None:
        """``[3, 3]`` the last estimate's face and hand points (CPU), or None before one exists."""
        if self.last_estimate is None:
            return None
        poses = self.model.link_poses(self.last_estimate[None].to(self.device))
        return self.model.blob_points_from_links(poses)[0].cpu()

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
            local = self._local_blobs(skin, predicted, area_factor=(4.0, 2.5, 2.5))  # the face blob includes the neck
            if bool(local.present.all()):
                return local
            return merge_blobs(local, self._fallback_blobs(skin, predicted, local))
        blobs = self.blob_detector(skin, self.last_blobs, None)
        if shirt is not None:  # the face just above the shirt's top, whatever global labelling said
            face = self.model.spec.blob_points[0].offset(s)  # head frame: x forward, z up
            guess = shirt.top_mm + torch.tensor([0.0, -(face[2] - 0.1 * s.torso_length), -face[0]])  # top ~ neck - 0.1 torso
            predicted = torch.zeros(3, 3)
            predicted[0] = guess
            head = self._local_blobs(skin, predicted, active=torch.tensor([True, False, False]), window_factor=3.0)
            # hands from the global search only within arm's reach of the shirt's shoulders
            reach = s.arm_reach + 150.0
            shoulders = shirt.top_mm[None] + torch.tensor([[s.shoulder_width / 2, 0.0, 0.0],
                                                           [-s.shoulder_width / 2, 0.0, 0.0]])
            near = torch.cdist(blobs.positions_mm[1:], shoulders).min(-1).values < reach
            keep = torch.cat((torch.tensor([False]), near))
            blobs = merge_blobs(head, blobs.only(keep))
        return blobs

    def _local_blobs(self, skin: torch.Tensor, predicted: torch.Tensor, **options) -> BlobObservation:
        """``imaging.local_blobs`` around ``predicted [3, 3]`` with the configured blob settings
        (``options``: its per-call arguments)."""
        b = self.config.blobs
        return local_blobs(skin, self.rig, predicted, self.blob_radii_mm, max_epipolar_px=b.max_epipolar_px,
                           row_edges=b.row_edge_disparity, drop_border_blobs=b.drop_border_blobs, **options)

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
        reach = s.arm_reach + 250.0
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
