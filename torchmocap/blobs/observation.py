"""The triangulated head and hand blobs of one stereo frame: :class:`BlobObservation`, with one row
per blob in the order of :data:`BLOB_NAMES`."""

from __future__ import annotations

from dataclasses import dataclass

import torch

__all__ = ["BLOB_NAMES", "HEAD", "LEFT_HAND", "RIGHT_HAND", "BlobObservation"]

BLOB_NAMES = ("head", "left_hand", "right_hand")
"""Row order of every per-blob tensor in :class:`BlobObservation`."""
HEAD, LEFT_HAND, RIGHT_HAND = 0, 1, 2
"""Row indices of the head and the hands."""


@dataclass(frozen=True)
class BlobObservation:
    """Triangulated head and hand blobs of one stereo frame (rows: :data:`BLOB_NAMES`).

    Attributes:
        positions_mm: ``[3, 3]`` float32 3D centroids in the left camera frame (mm); zeros
            where missing (the paper's ``c_i = 0``).
        present: ``[3]`` bool, which rows were observed.
        centroids_px: ``[3, 2, 2]`` float32 (row, camera, uv) pixel centroids in the left and
            right image; zeros where missing.
        areas_px: ``[3, 2]`` float32 (row, camera) blob areas in pixels; zeros where missing.
    """

    positions_mm: torch.Tensor
    present: torch.Tensor
    centroids_px: torch.Tensor
    areas_px: torch.Tensor

    @staticmethod
    def missing() -> "BlobObservation":
        """An observation with all three blobs missing."""
        return BlobObservation(torch.zeros(3, 3), torch.zeros(3, dtype=torch.bool),
                               torch.zeros(3, 2, 2), torch.zeros(3, 2))

    def only(self, keep: torch.Tensor) -> "BlobObservation":
        """The observation with only the rows where ``keep [3]`` (bool) is set; the others are
        marked missing and zeroed."""
        return BlobObservation(self.positions_mm * keep[:, None], self.present & keep,
                               self.centroids_px * keep[:, None, None], self.areas_px * keep[:, None])

    def to(self, device=None) -> "BlobObservation":
        """The same observation on another device."""
        return BlobObservation(self.positions_mm.to(device), self.present.to(device),
                               self.centroids_px.to(device), self.areas_px.to(device))
