"""Subject measurements (``subject.yaml``, ``docs/formats.md``), in millimetres but for a few ratios."""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from pathlib import Path

import yaml

from torchmocap.schema import is_finite_number, read_yaml

__all__ = ["SubjectError", "SubjectMeasurements", "load_subject", "save_subject"]


class SubjectError(ValueError):
    """``subject.yaml`` is unreadable, has an unknown key or an impossible value."""


RATIOS = ("hem_width_ratio", "face_forward_ratio", "face_drop_ratio", "face_radius_ratio")
"""The measurements that are ratios, not lengths in mm."""

HUMAN_RANGES = {
    "shoulder_width": (150.0, 600.0), "torso_length": (200.0, 800.0), "neck_to_head": (90.0, 400.0),
    "head_radius": (50.0, 180.0), "upper_arm_length": (120.0, 600.0), "forearm_length": (100.0, 550.0),
    "hand_length": (30.0, 250.0), "torso_radius": (60.0, 350.0), "torso_depth_radius": (40.0, 300.0),
    "shirt_hem_below_pelvis": (0.0, 400.0), "waist_height": (0.0, 400.0), "hem_width_ratio": (0.3, 1.5),
    "upper_arm_radius": (20.0, 150.0), "forearm_radius": (15.0, 120.0), "hand_radius": (15.0, 120.0),
    "face_forward_ratio": (0.0, 1.0), "face_drop_ratio": (0.0, 1.0), "face_radius_ratio": (0.2, 1.5),
    "hip_width": (80.0, 450.0), "thigh_length": (150.0, 800.0), "shin_length": (150.0, 800.0),
    "thigh_radius": (30.0, 200.0), "shin_radius": (20.0, 150.0),
}
"""The values a ``subject.yaml`` may hold, per key: (lowest, highest), mm for lengths. Generous
bounds, from a small child (about 1 m tall, 0.55 x the default adult) to a very large adult
(about 2.2 m, 1.3 x, with the widths of a heavy build); a value outside them is not a person's but
a unit or a typing mistake (a subject.yaml in metres or centimetres, an arm of 10 m)."""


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
            if not is_finite_number(value) or value <= 0:
                unit = " (a ratio)" if f.name in RATIOS else " of mm"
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


def _check_human(path: Path, key: str, value: float) -> None:
    """A ``subject.yaml`` value within :data:`HUMAN_RANGES`, else a :class:`SubjectError` that
    says what the value likely is (metres, centimetres, a percentage)."""
    lo, hi = HUMAN_RANGES[key]
    if lo <= value <= hi:
        return
    if key in RATIOS:
        hint = (f"it looks like a percentage (write {value / 100:g})" if lo <= value / 100 <= hi
                else "a typing mistake?")
        raise SubjectError(f"{path}: key '{key}' is {value:g}, but this ratio lies between {lo:g} and {hi:g} for "
                           f"a person: {hint}")
    for factor, unit in ((1000.0, "metres"), (10.0, "centimetres"), (25.4, "inches")):
        if lo <= value * factor <= hi:
            hint = f"it looks like {unit} (subject.yaml is in mm: {value:g} {unit} = {value * factor:g} mm)"
            break
    else:
        hint = "a typing mistake, or another unit? (subject.yaml is in mm)"
    raise SubjectError(f"{path}: key '{key}' is {value:g} mm, not a person's (between {lo:g} and {hi:g} mm): {hint}")


def load_subject(path) -> SubjectMeasurements:
    """Read ``subject.yaml``; missing keys take their defaults.

    Raises:
        SubjectError: naming the file and the key for unknown keys, impossible values and values
            outside :data:`HUMAN_RANGES` (the message names the likely unit mistake).
    """
    path = Path(path)
    data = read_yaml(path, SubjectError, "subject")
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise SubjectError(f"{path}: expected a mapping of measurement names to values (mm, or a ratio)")
    known = {f.name for f in fields(SubjectMeasurements)}
    for key, value in data.items():
        if key not in known:
            raise SubjectError(f"{path}: unknown key {str(key)!r} (known: {', '.join(sorted(known))})")
        if not is_finite_number(value) or value <= 0:
            what = "a positive finite ratio" if key in RATIOS else "a positive finite number of mm"
            raise SubjectError(f"{path}: key '{key}' must be {what}, got {value!r}")
        _check_human(path, key, float(value))
    return SubjectMeasurements(**{k: float(v) for k, v in data.items()})


def save_subject(subject: SubjectMeasurements, path) -> None:
    Path(path).write_text(yaml.safe_dump(subject.to_dict(), sort_keys=False))
