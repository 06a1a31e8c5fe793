"""Labelling matched skin blobs as head / left_hand / right_hand (paper §3.3).

With predicted 3D positions (the tracker's estimate) or, failing those, a previous
:class:`BlobObservation`, each label takes the matched blob nearest to its prediction, jointly
over all labels (brute force over the few injective assignments), within
``BlobConfig.max_prediction_distance_mm``. Without any prediction: the head is the highest
matched blob (smallest v in the left image) among the large ones (area at least
``head_min_area_fraction`` of the largest), the hands are the two largest other blobs within
``max_hand_head_distance_mm`` of the head, and the sides follow from the image: the subject is
assumed to face the cameras, so the subject's LEFT hand is the one at the LARGER u (image right);
a single hand is left if it lies right of the head in the image.

Everything is a small vectorised tensor op over the few injective assignments of the three labels
to the K blobs (``K <= max_candidates``).
"""

from __future__ import annotations

import itertools
from functools import lru_cache

import torch

from torchmocap.blobs.config import BlobConfig
from torchmocap.blobs.observation import HEAD, LEFT_HAND, RIGHT_HAND

__all__ = ["label_blobs", "assign_nearest"]


@lru_cache(maxsize=None)
def _assignments(k: int) -> torch.Tensor:
    """``[A, 3]`` long: all injective maps of the 3 labels to ``range(k)`` or -1 (missing)."""
    rows = [a for a in itertools.product(range(-1, k), repeat=3)
            if len([x for x in a if x >= 0]) == len({x for x in a if x >= 0})]
    return torch.tensor(rows, dtype=torch.long).reshape(-1, 3)


def _assignment_costs(cost: torch.Tensor, missing: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Every injective labelling ``A [nA, 3]`` of K blobs (``_assignments``) and its per-label
    costs ``[nA, 3]``: ``cost [3, K]`` of the blob a label takes, ``missing`` where it takes none."""
    A = _assignments(cost.shape[1])
    per = torch.where(A >= 0, cost[torch.arange(3), A.clamp(min=0)],
                      torch.full(A.shape, missing, dtype=cost.dtype))
    return A, per


def _label_heuristic(X: torch.Tensor, uv: torch.Tensor, area: torch.Tensor,
                     config: BlobConfig) -> torch.Tensor:
    """Labels without predictions (module docstring). Returns ``[3]`` long, -1 = missing."""
    out = torch.full((3,), -1, dtype=torch.long)
    K = X.shape[0]
    if K == 0:
        return out
    large = area >= config.head_min_area_fraction * area.max()
    v = torch.where(large, uv[:, 1], torch.full_like(uv[:, 1], float("inf")))
    head = int(torch.argmin(v))
    out[HEAD] = head
    others = torch.ones(K, dtype=torch.bool)
    others[head] = False
    others &= torch.linalg.norm(X - X[head], dim=-1) <= config.max_hand_head_distance_mm
    cand = torch.nonzero(others).flatten()
    cand = cand[torch.argsort(area[cand], descending=True, stable=True)][:2]
    if cand.numel() == 2:
        by_u = cand[torch.argsort(uv[cand, 0], descending=True)]  # larger u first = left hand
        out[LEFT_HAND], out[RIGHT_HAND] = by_u[0], by_u[1]
    elif cand.numel() == 1:
        side = LEFT_HAND if uv[cand[0], 0] > uv[head, 0] else RIGHT_HAND
        out[side] = cand[0]
    return out


def label_blobs(X_mm: torch.Tensor, uv_left: torch.Tensor, areas_px: torch.Tensor,
                config: BlobConfig = BlobConfig(), predicted_mm: torch.Tensor | None = None,
                predicted_valid: torch.Tensor | None = None) -> torch.Tensor:
    """Give the matched blobs the labels head / left_hand / right_hand.

    Args:
        X_mm: ``[K, 3]`` triangulated blobs (left camera frame, mm).
        uv_left: ``[K, 2]`` their centroids in the left image (px).
        areas_px: ``[K]`` their areas (px, e.g. mean of the two images).
        config: labelling settings.
        predicted_mm: optional ``[3, 3]`` predicted positions (rows :data:`BLOB_NAMES`, mm).
        predicted_valid: optional ``[3]`` bool, which predictions to use (default: all).
    Returns:
        ``[3]`` long: index into the K blobs for head, left_hand, right_hand; -1 = missing.
    """
    K = X_mm.shape[0]
    X_mm = X_mm.to(torch.float64)
    if predicted_mm is None or K == 0:
        return _label_heuristic(X_mm, uv_left, areas_px, config)
    P = torch.as_tensor(predicted_mm, dtype=torch.float64).reshape(3, 3)
    pv = torch.ones(3, dtype=torch.bool) if predicted_valid is None else \
        torch.as_tensor(predicted_valid, dtype=torch.bool).reshape(3)
    if not bool(pv.any()):
        return _label_heuristic(X_mm, uv_left, areas_px, config)
    gate = config.max_prediction_distance_mm
    dist = torch.cdist(P, X_mm)  # [3, K]
    # predicted labels: distance within the gate; unpredicted labels: any blob, at a cost just
    # under that of leaving the label missing (so predicted labels claim their blobs first)
    cost = torch.where(pv[:, None], torch.where(dist <= gate, dist, torch.full_like(dist, float("inf"))),
                       torch.full_like(dist, 0.9 * gate))
    A, per = _assignment_costs(cost, gate)  # [nA, 3] each
    # an unpredicted hand must lie within arm's reach of the head (predicted or assigned)
    head_pos = P[HEAD].expand(A.shape[0], 3) if bool(pv[HEAD]) else X_mm[A[:, HEAD].clamp(min=0)]
    head_known = pv[HEAD] | (A[:, HEAD] >= 0)  # [nA]
    for hand in (LEFT_HAND, RIGHT_HAND):
        if not bool(pv[hand]):
            far = torch.linalg.norm(X_mm[A[:, hand].clamp(min=0)] - head_pos, dim=-1) > \
                config.max_hand_head_distance_mm
            per[:, hand] = torch.where((A[:, hand] >= 0) & head_known & far,
                                       torch.full_like(per[:, hand], float("inf")), per[:, hand])
    best = A[torch.argmin(per.sum(-1))].clone()
    if not bool(pv[LEFT_HAND]) and not bool(pv[RIGHT_HAND]):
        hands = best[1:][best[1:] >= 0]  # image sides decide, as without predictions
        if hands.numel() == 2:
            by_u = hands[torch.argsort(uv_left[hands, 0], descending=True)]
            best[LEFT_HAND], best[RIGHT_HAND] = by_u[0], by_u[1]
        elif hands.numel() == 1 and best[HEAD] >= 0:
            best[LEFT_HAND] = best[RIGHT_HAND] = -1
            best[LEFT_HAND if uv_left[hands[0], 0] > uv_left[best[HEAD], 0] else RIGHT_HAND] = hands[0]
    return best


_UNLABELLED = 1e6  # cost of a label left missing: larger than any sum of distances


def assign_nearest(positions_mm: torch.Tensor, predicted_mm: torch.Tensor, allowed: torch.Tensor) -> torch.Tensor:
    """The injective labelling of K blobs that gives the most labels a blob, then has the least
    total distance to the labels' predictions, using only ``allowed`` pairs.

    Args:
        positions_mm: ``[K, 3]`` blobs.
        predicted_mm: ``[3, 3]`` predicted head, left hand, right hand.
        allowed: ``[3, K]`` bool, which blob each label may take.
    Returns:
        ``[3]`` long, index into the K blobs; -1 = missing.
    """
    K = positions_mm.shape[0]
    if K == 0:
        return torch.full((3,), -1, dtype=torch.long)
    dist = torch.cdist(predicted_mm.to(torch.float64), positions_mm.to(torch.float64))  # [3, K]
    cost = torch.where(allowed, dist, torch.full_like(dist, float("inf")))
    A, per = _assignment_costs(cost, _UNLABELLED)
    return A[torch.argmin(per.sum(-1))].clone()
