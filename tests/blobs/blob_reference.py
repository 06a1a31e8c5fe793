"""The blob stage as it was before issue 17's speed-up, kept as the slow reference of
``test_fast_blobs.py``: whole-window distances, ``cv2.connectedComponentsWithStats``, the whole
image's distance transform and per-pixel discs, and the torch rig's (``geometry.camera``)
epipolar distance and triangulation on every call. The fast code must give the same blobs."""

import cv2
import numpy as np
import torch

from torchmocap.blobs import BlobConfig, BlobObservation, Blobs, MatchedBlobs
from torchmocap.blobs.detection import _UNMATCHED, _mask_to_uint8, _permutations
from torchmocap.blobs.local_search import _touches_border, _triangulation_pair


def torch_rig(rig):
    """The float64 CPU torch rig of a ``StereoRig`` or a ``HostRig``."""
    return getattr(rig, "rig64", rig).to(device="cpu", dtype=torch.float64)


def component_near(mask: np.ndarray, centre, half: int, max_area: float, min_area: float = 0.0,
                    whole_labels: np.ndarray | None = None):
    """The skin component nearest ``centre`` in a window (old: OpenCV's statistics, the whole window's distances)."""
    H, W = mask.shape
    cu, cv_ = int(round(centre[0])), int(round(centre[1]))
    x0, x1 = max(0, cu - half), min(W, cu + half + 1)
    y0, y1 = max(0, cv_ - half), min(H, cv_ + half + 1)
    if x0 >= x1 or y0 >= y1:
        return None
    crop = mask[y0:y1, x0:x1]
    n, labels, stats, cents = cv2.connectedComponentsWithStats(crop, connectivity=8)
    if n < 2:
        return None
    ys, xs = np.mgrid[y0:y1, x0:x1]
    d2 = (xs - centre[0]) ** 2 + (ys - centre[1]) ** 2
    d2 = np.where(labels > 0, d2, np.inf)
    nearest = int(np.argmin(d2))
    k = int(labels.flat[nearest])
    if not np.isfinite(d2.min()) or d2.min() > half * half:
        return None
    area = float(stats[k, cv2.CC_STAT_AREA])
    if area > max_area or area < min_area:  # merged with skin-coloured background, or a fragment
        return None
    component = labels == k
    v = np.flatnonzero(component.any(1))
    covered = component[v]
    u_first = covered.argmax(1)
    u_last = covered.shape[1] - 1 - covered[:, ::-1].argmax(1)
    whole = None if whole_labels is None else int(whole_labels[y0:y1, x0:x1].flat[nearest])
    return cents[k] + np.array([x0, y0]), area, (v + y0, u_first + x0, u_last + x0), whole


def local_blobs(skin: torch.Tensor, rig, predicted_mm: torch.Tensor, radii_mm, active=None,
                max_epipolar_px: float = 4.0, window_factor: float = 2.5, area_factor: float = 2.5,
                min_area_factor: float = 0.25, row_edges: bool = True,
                hand_area_ratio: float = 1.6, hands_off_face: bool = True,
                one_hand_per_blob: bool = True, drop_border_blobs: bool = True, host_rig=None) -> BlobObservation:
    """``blobs.local_blobs`` as it was: the torch rig's epipolar distance and triangulation."""
    rig64 = torch_rig(rig)
    masks = (skin[:, 0].detach().cpu().numpy() > 0.5).astype(np.uint8)
    # host-side image work on the two masks (not the particle path): each labelled once, whole
    whole_labels = ([cv2.connectedComponents(m, connectivity=8)[1] for m in masks]
                    if hands_off_face or one_hand_per_blob else [None, None])
    pred = torch.as_tensor(predicted_mm, dtype=torch.float64).cpu()
    uv, z = rig64.project_with_depth(pred)  # [3, 2, 2], [3, 2]
    focal = float(rig64.left.K[0, 0])
    positions = torch.zeros(3, 3)
    present = torch.zeros(3, dtype=torch.bool)
    centroids = torch.zeros(3, 2, 2)
    areas = torch.zeros(3, 2)
    area_factors = np.broadcast_to(np.asarray(area_factor, dtype=float), (3,))
    found_rows: dict[int, tuple] = {}  # row -> (centroids [2 cameras], areas [2], triangulation pair)
    face_components = (None, None)  # the face's whole component in each image, once found
    hand_components: dict[int, tuple] = {}  # hand row -> (whole components, px from its prediction)
    for k in range(3):  # the three named blobs (host-side image work, not the particle path)
        if (active is not None and not bool(active[k])) or bool((z[k] <= 100).any()):
            continue
        r_px = float(radii_mm[k]) * focal / float(z[k].mean())
        half = max(4, int(round(window_factor * r_px)))
        disc = np.pi * r_px ** 2
        found = [component_near(masks[c], uv[k, c].numpy(), half, area_factors[k] * disc, min_area_factor * disc,
                                 whole_labels[c]) for c in range(2)]
        if any(f is None for f in found):
            continue
        if drop_border_blobs and any(_touches_border(f[2], masks.shape[1:]) for f in found):
            continue
        components = (found[0][3], found[1][3])
        if k == 0:
            face_components = components
        else:
            if hands_off_face and any(a == b for a, b in zip(components, face_components)):
                continue
            if max(found[0][1], found[1][1]) > hand_area_ratio * min(found[0][1], found[1][1]):
                continue
            gap = float(np.linalg.norm(found[0][0] - uv[k, 0].numpy()))
            other = hand_components.get(3 - k)
            if one_hand_per_blob and other is not None and any(a == b for a, b in zip(components, other[0])):
                if gap >= other[1]:
                    continue  # the other hand, nearer its prediction, keeps the blob
                del found_rows[3 - k]
            hand_components[k] = (components, gap)
        dv = float(uv[k, 1, 1] - uv[k, 0, 1])  # the rig's vertical offset near the prediction
        found_rows[k] = ([found[0][0], found[1][0]], [found[0][1], found[1][1]],
                         _triangulation_pair(found, dv, row_edges))
    if found_rows:  # the epipolar check (on the centroids) and triangulation of all found pairs at once
        rows = list(found_rows)
        centres = torch.tensor(np.asarray([found_rows[k][0] for k in rows]), dtype=torch.float64)  # [R, 2, 2]
        ok = rig64.epipolar_distance(centres[:, 0], centres[:, 1]) <= max_epipolar_px
        pairs = torch.tensor(np.asarray([found_rows[k][2] for k in rows]), dtype=torch.float64)
        X = rig64.triangulate(pairs[:, 0], pairs[:, 1]).float()
        idx = torch.tensor(rows)[ok]
        positions[idx] = X[ok]
        present[idx] = True
        centroids[idx] = pairs[ok].float()
        areas[idx] = torch.tensor([found_rows[k][1] for k in rows], dtype=torch.float32)[ok]
    return BlobObservation(positions, present, centroids, areas)


def find_blobs(mask, config: BlobConfig = BlobConfig(), first=None) -> Blobs:
    """``blobs.find_blobs`` as it was: ``cv2.connectedComponentsWithStats``; ``first`` by a loop
    over the regions."""
    m = _mask_to_uint8(mask)
    _, labels, stats, centroids = cv2.connectedComponentsWithStats(m, connectivity=config.connectivity,
                                                                   ltype=cv2.CV_32S)
    stats = torch.from_numpy(stats[1:].astype(np.float64))  # drop the background label 0
    cent = torch.from_numpy(np.ascontiguousarray(centroids[1:], dtype=np.float64))
    area = stats[:, cv2.CC_STAT_AREA]
    w, h = stats[:, cv2.CC_STAT_WIDTH], stats[:, cv2.CC_STAT_HEIGHT]
    aspect = torch.maximum(w, h) / torch.minimum(w, h)
    keep = (area >= config.min_area_px) & (area <= config.max_area_px) & (aspect <= config.max_aspect)
    if config.drop_border_blobs:
        H, W = m.shape
        x, y = stats[:, cv2.CC_STAT_LEFT], stats[:, cv2.CC_STAT_TOP]
        keep &= (x > 0) & (y > 0) & (x + w < W) & (y + h < H)
    idx = torch.nonzero(keep).flatten()
    idx = idx[torch.argsort(area[idx], descending=True, stable=True)]
    if first is not None and len(idx) > config.max_candidates:
        inside = _mask_to_uint8(first) > 0
        touched = [bool(inside[labels == int(k) + 1].any()) for k in idx]
        idx = idx[[k for k, t in enumerate(touched) if t] + [k for k, t in enumerate(touched) if not t]]
    idx = idx[: config.max_candidates]
    return Blobs(cent[idx], area[idx], stats[idx, :4])


def match_blobs(left: Blobs, right: Blobs, rig, config: BlobConfig = BlobConfig()):
    """``blobs.match_blobs`` as it was: the torch rig on all ``[M, N]`` pairs."""
    M, N = len(left), len(right)
    if M == 0 or N == 0:
        empty = torch.zeros(0, dtype=torch.long)
        return empty, empty, torch.zeros(0, 3, dtype=torch.float64)
    uvl = left.centroids_px[:, None, :].expand(M, N, 2)
    uvr = right.centroids_px[None, :, :].expand(M, N, 2)
    epi = rig.epipolar_distance(uvl, uvr).to(torch.float64)  # [M, N] px
    X = rig.triangulate(uvl, uvr).to(torch.float64)  # [M, N, 3] left camera frame
    z_left = X[..., 2]
    z_right = X @ rig.R.to(torch.float64)[2] + rig.T_mm.to(torch.float64)[2]
    size_ratio = torch.maximum(left.areas_px[:, None], right.areas_px[None, :]) / \
        torch.minimum(left.areas_px[:, None], right.areas_px[None, :])
    asp_l = left.boxes_px[:, 3] / left.boxes_px[:, 2]
    asp_r = right.boxes_px[:, 3] / right.boxes_px[:, 2]
    asp_change = torch.maximum(asp_l[:, None], asp_r[None, :]) / torch.minimum(asp_l[:, None], asp_r[None, :])
    valid = ((epi <= config.max_epipolar_px) & (size_ratio <= config.max_size_ratio)
             & (asp_change <= config.max_aspect_ratio_change)
             & (z_left >= config.min_depth_mm) & (z_left <= config.max_depth_mm)
             & (z_right >= config.min_depth_mm) & (z_right <= config.max_depth_mm)
             & torch.isfinite(X).all(-1))
    cost = (epi / config.max_epipolar_px + size_ratio.log() / np.log(config.max_size_ratio)
            + asp_change.log() / np.log(config.max_aspect_ratio_change))
    n = max(M, N)
    padded = torch.full((n, n), _UNMATCHED, dtype=torch.float64)
    padded[:M, :N] = torch.where(valid, cost, torch.full_like(cost, _UNMATCHED))
    perms = _permutations(n)  # [P, n]: row i is matched to column perms[p, i]
    total = padded.gather(1, perms.T).T.sum(-1)  # [P]
    cols = perms[torch.argmin(total)]  # [n]
    rows = torch.arange(n)
    real = (rows < M) & (cols < N)  # drop the padding
    rows, cols = rows[real], cols[real]
    matched = valid[rows, cols]  # an invalid pair at cost _UNMATCHED means both unmatched
    il, ir = rows[matched], cols[matched]
    return il, ir, X[il, ir]


def matched_blobs(skin, rig, config: BlobConfig = BlobConfig(), first=None) -> MatchedBlobs:
    """``blobs.matched_blobs`` as it was."""
    if skin.shape[0] != 2:
        raise ValueError(f"matched_blobs: expected the 2 skin masks of a stereo pair, got {tuple(skin.shape)}")
    rig = torch_rig(rig)
    pick = (None, None) if first is None else (first[0], first[1])
    left, right = find_blobs(skin[0], config, pick[0]), find_blobs(skin[1], config, pick[1])
    il, ir, X = match_blobs(left, right, rig, config)
    return MatchedBlobs(X, torch.stack((left.centroids_px[il], right.centroids_px[ir]), dim=1),
                        torch.stack((left.areas_px[il], right.areas_px[ir]), dim=1))


def attached_to_shirt(blobs, shirt: torch.Tensor, radii_mm, focal_px: float, factor: float = 2.5,
                      margin_px: float = 2.0):
    """``blobs.attached_to_shirt`` as it was: the distance transform of the whole image."""
    if not bool(blobs.present.any()):
        return blobs
    not_shirt = (shirt[:, 0].detach().cpu().numpy() <= 0.5).astype(np.uint8)
    C, H, W = not_shirt.shape
    # distance (px) of every pixel to the nearest shirt pixel, per image (host-side, per frame)
    dist = np.stack([cv2.distanceTransform(not_shirt[c], cv2.DIST_L2, 3) for c in range(C)])
    uv = blobs.centroids_px.round().long()  # [3, C, 2]
    u, v = uv[..., 0].clamp(0, W - 1).numpy(), uv[..., 1].clamp(0, H - 1).numpy()
    gap = torch.from_numpy(dist[np.arange(C)[None, :], v, u])  # [3, C]
    depth = blobs.positions_mm[:, 2].clamp(min=100.0)
    limit = factor * torch.as_tensor(radii_mm, dtype=torch.float32) * focal_px / depth + margin_px  # [3]
    keep = blobs.present & (gap <= limit[:, None]).all(-1)
    if bool((keep == blobs.present).all()):
        return blobs
    return blobs.only(keep)


def blob_discs(search, points_mm: torch.Tensor, size) -> torch.Tensor:
        """``BlobSearch._blob_discs`` as it was: every pixel's distance to every disc centre."""
        H, W = size
        uv, z = search.rig.project_with_depth(points_mm.to(torch.float64))  # [3, C, 2], [3, C]
        r = torch.tensor(search.radii_mm, dtype=torch.float64)[:, None] * search.focal_px / z.clamp(min=100.0)
        v = torch.arange(H, dtype=torch.float64)[:, None]
        u = torch.arange(W, dtype=torch.float64)[None, :]
        d2 = (u - uv[..., 0, None, None]) ** 2 + (v - uv[..., 1, None, None]) ** 2  # [3, C, H, W]
        return (d2 < (search.settings.keep_out_radii * r[..., None, None]) ** 2).any(0)[:, None]
