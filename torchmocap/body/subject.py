"""Subject measurements (``subject.yaml``, ``docs/formats.md``), in millimetres but for a few ratios."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import yaml

__all__ = ["SubjectError", "SubjectMeasurements", "load_subject", "save_subject"]


class SubjectError(ValueError):
    """``subject.yaml`` is unreadable, has an unknown key or an impossible value."""


RATIOS = ("hem_width_ratio", "face_forward_ratio", "face_drop_ratio", "face_radius_ratio")
"""The measurements that are ratios, not lengths in mm."""


@dataclass(frozen=True)
class SubjectMeasurements:
    """Body measurements of the tracked person (mm). Defaults: an average adult."""

    shoulder_width: float = 360.0
    """Distance between the two shoulder joint centres."""
    torso_length: float = 480.0
    """Pelvis to the midpoint of the shoulders (the ``neck`` key point)."""
    neck_to_head: float = 230.0
    """Midpoint of the shoulders to the head centre."""
    head_radius: float = 105.0
    upper_arm_length: float = 300.0
    """Shoulder to elbow."""
    forearm_length: float = 260.0
    """Elbow to wrist."""
    hand_length: float = 80.0
    """Wrist to hand centre."""
    torso_radius: float = 150.0
    """Half width of the torso (left-right)."""
    torso_depth_radius: float = 105.0
    """Half depth of the torso (front-back); the torso is an elliptic cylinder."""
    shirt_hem_below_pelvis: float = 30.0
    """How far the shirt reaches below the pelvis joint (its hem is an edge the tracker uses)."""
    waist_height: float = 80.0
    """Height above the pelvis joint below which the shirt narrows toward its hem."""
    hem_width_ratio: float = 0.82
    """Half width (and depth) of the shirt at its hem over ``torso_radius`` (and
    ``torso_depth_radius``): a shirt hangs narrower over the hips than over the chest."""
    upper_arm_radius: float = 50.0
    forearm_radius: float = 40.0
    hand_radius: float = 45.0
    face_forward_ratio: float = 0.15
    """How far the face (the head's skin blob) sits in front of the head centre, in head radii:
    hair covers the top and back of the head, so the skin blob's centroid is not the centre."""
    face_drop_ratio: float = 0.3
    """How far the face sits below the head centre, in head radii."""
    face_radius_ratio: float = 0.8
    """Radius of the face's skin region over ``head_radius`` (the blob search's window and area
    scale)."""
    hip_width: float = 200.0
    """Distance between the hip joint centres (full-body model)."""
    thigh_length: float = 430.0
    shin_length: float = 420.0
    thigh_radius: float = 75.0
    shin_radius: float = 55.0

    def __post_init__(self):
        for f in fields(self):
            value = getattr(self, f.name)
            if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value) or value <= 0:
                unit = "" if f.name in RATIOS else " of mm"
                raise SubjectError(f"subject measurement '{f.name}' must be a positive finite number{unit}, got {value!r}")

    @property
    def arm_reach(self) -> float:
        """Shoulder to hand tip with the arm straight (mm)."""
        return self.upper_arm_length + self.forearm_length + self.hand_length

    def scaled(self, factor: float) -> "SubjectMeasurements":
        """All lengths multiplied by ``factor`` (a taller or shorter person); ratios stay."""
        return SubjectMeasurements(**{k: v if k in RATIOS else v * factor for k, v in asdict(self).items()})

    def to_dict(self) -> dict[str, float]:
        return {k: float(v) for k, v in asdict(self).items()}


def load_subject(path) -> SubjectMeasurements:
    """Read ``subject.yaml``; missing keys take their defaults.

    Raises:
        SubjectError: naming the file and the key for unknown keys and impossible values.
    """
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except FileNotFoundError:
        raise SubjectError(f"{path}: subject file not found") from None
    except yaml.YAMLError as exc:
        raise SubjectError(f"{path}: not valid YAML ({exc})") from None
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise SubjectError(f"{path}: expected a mapping of measurement names to mm")
    known = {f.name for f in fields(SubjectMeasurements)}
    for key, value in data.items():
        if key not in known:
            raise SubjectError(f"{path}: unknown key '{key}' (known: {', '.join(sorted(known))})")
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
            raise SubjectError(f"{path}: key '{key}' must be a positive finite number of mm, got {value!r}")
    return SubjectMeasurements(**{k: float(v) for k, v in data.items()})


def save_subject(subject: SubjectMeasurements, path) -> None:
    Path(path).write_text(yaml.safe_dump(subject.to_dict(), sort_keys=False))
