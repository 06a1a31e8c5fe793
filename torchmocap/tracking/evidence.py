"""Whether a frame shows a person, and the errors of a sequence that cannot show one.

A (re-)initialisation needs a person in view (``tracker.init_needs_person``): the shirt region
(``blobs.shirt.measure_shirt``) in both images, of human size at a plausible depth, with
consistent disparity, and a face blob above it. Without one the tracker keeps ``searching`` and
writes no estimate. Two errors stop a run: ``ShirtNotFound`` (no shirt colour shows a person in
the first ``tracker.learn_colors_frames`` frames) and ``CamerasSwapped`` (the shirt region
triangulates behind the cameras: negative disparity). Both are ``SequenceError``\\ s, so the
commands print one ``error:`` line and exit with code 2.
"""

from __future__ import annotations

from dataclasses import replace

from torchmocap.blobs import BlobObservation, ShirtAnchor
from torchmocap.blobs.depth_edges import cut_at_depth_edges
from torchmocap.blobs.shirt import measure_shirt
from torchmocap.body import SubjectMeasurements
from torchmocap.sources import SequenceError
from torchmocap.tracking.config import TrackerConfig

__all__ = ["CamerasSwapped", "ShirtNotFound", "colours_tool_hint", "person_problem", "person_shirt", "shirt_problem",
           "swapped_message", "looks_swapped"]


class ShirtNotFound(SequenceError):
    """No shirt colour shows a person in the first frames."""


class CamerasSwapped(SequenceError):
    """The shirt region has negative disparity: left and right images seem swapped."""


def colours_tool_hint(seq: str = "SEQ") -> str:
    """The command that learns the colours from a box around the shirt."""
    return (f"learn the colours with `python -m torchmocap.colors {seq} --frame K --shirt-box X0 Y0 X1 Y1 --out "
            f"colors.yaml` on a frame K that shows the person (the box inside the shirt), then track with "
            f"`--config colors.yaml`")


def swapped_message(anchor: ShirtAnchor) -> str:
    """The error text of a shirt region that triangulates behind the cameras."""
    return (f"left and right seem swapped: the shirt region lies {-anchor.disparity_px:.0f} px further left in the "
            f"left image than in the right one (negative disparity; it triangulates {-anchor.depth_mm:.0f} mm "
            f"behind the cameras); swap the left/ and right/ images (or videos), or check R and T in calib.yaml")


def looks_swapped(anchor: ShirtAnchor | None, t: TrackerConfig) -> bool:
    """Whether a shirt region is evidence of swapped cameras: it triangulates behind them, at a
    distance a person could stand at (``t.person_depth_range_mm``) were the images swapped. A
    region that lies farther (far behind: a disparity of a few pixels) is two different regions
    matched across the images (clutter of the shirt's colour), not a swap."""
    if anchor is None or anchor.depth_mm >= 0:
        return False
    near, far = t.person_depth_range_mm
    return near <= -anchor.depth_mm <= far


def person_shirt(maps, rig, edges=None) -> tuple:
    """``(maps, ShirtAnchor or None)``: the shirt region (``blobs.shirt.measure_shirt``) of maps
    ``[C, 1, H, W]`` and the maps it was measured on. With ``edges [2, H, W]``
    (``blobs.depth_edges``) the shirt mask is cut at the depth edges first (the anchor None when
    the cut region lies behind the cameras: pieces of two regions matched), unless the uncut
    region lies behind the cameras (swapped cameras are told by the uncut region)."""
    anchor = measure_shirt(maps.shirt, rig)
    if edges is None or anchor is None or anchor.depth_mm <= 0:
        return maps, anchor
    maps = replace(maps, shirt=cut_at_depth_edges(maps.shirt, edges))
    anchor = measure_shirt(maps.shirt, rig)
    return maps, (anchor if anchor is not None and anchor.depth_mm > 0 else None)


def shirt_problem(anchor: ShirtAnchor | None, subject: SubjectMeasurements, t: TrackerConfig) -> str | None:
    """Why the shirt region ``anchor`` (``measure_shirt``; None: not in both images) is not a
    person's shirt, or None when it can be: a depth in ``t.person_depth_range_mm``, top and
    bottom depths within ``t.person_depth_agreement`` of each other, height and width within
    ``t.person_size_factor`` of the subject's (see ``TrackerConfig.person_size_factor``)."""
    if anchor is None:
        return "no region of that colour in both images"
    near, far = t.person_depth_range_mm
    depth = anchor.depth_mm
    if not near <= depth <= far:
        return f"its region triangulates to {depth:.0f} mm, outside [{near:.0f}, {far:.0f}] mm"
    z_top, z_bottom = float(anchor.top_mm[2]), float(anchor.bottom_mm[2])
    if abs(z_top - z_bottom) > t.person_depth_agreement * depth:
        return f"its top and bottom triangulate to inconsistent depths ({z_top:.0f} and {z_bottom:.0f} mm)"
    s, f = subject, t.person_size_factor
    arm = s.upper_arm_length + s.forearm_length + s.hand_length
    height = float((anchor.top_mm - anchor.bottom_mm).norm())
    if not s.torso_length / f <= height <= f * (s.torso_length + arm):
        return f"its region is {height:.0f} mm tall, not a shirt's height"
    if not s.shoulder_width / f <= anchor.width_mm <= f * (s.shoulder_width + 2 * arm):
        return f"its region is {anchor.width_mm:.0f} mm wide, not a shirt's width"
    return None


def person_problem(anchor: ShirtAnchor | None, blobs: BlobObservation, subject: SubjectMeasurements,
                   t: TrackerConfig) -> str | None:
    """Why a frame does not show a person to start on (``shirt_problem``, no face blob, or a face
    blob not at the shirt's depth: ``TrackerConfig.person_face_disparity_px``), or None when it
    does."""
    problem = shirt_problem(anchor, subject, t)
    if problem is not None:
        return f"shirt: {problem}"
    if not bool(blobs.present[0]):
        return "no face blob above the shirt"
    face_disparity = float(blobs.centroids_px[0, 0, 0] - blobs.centroids_px[0, 1, 0])
    if abs(face_disparity - anchor.disparity_px) > t.person_face_disparity_px:
        return (f"the face blob's disparity ({face_disparity:.1f} px) is not the shirt's "
                f"({anchor.disparity_px:.1f} px): not at the shirt's depth")
    return None
