"""The development suite's two splits: a tuning split and a report split, with different motions.

Every tuning decision (presets, thresholds, which mechanism to keep) is measured on the tuning
split only; every accuracy figure the project reports is the report split's. The splits share
no motion, and the report split holds the only clips of CMU subject 3, so it has a person the
tuning split never saw. Seeds differ too: each sequence's seed is drawn from its split, motion
and level.

Each sequence is randomised from its seed (:func:`plan_sequence`): the subject's initial facing
(front, side or back views; the clip's own turns come on top), where in the clip it starts, and
the clip's own root travel kept (walking towards and away, sideways, out of the frame in part).
Every sequence also has a randomised person (``SceneConfig.randomise_body``: stature,
proportions, cross-sections, loose or tight shirt, sleeves, skin, light, and a ``subject.yaml``
with realistic measurement errors) in a shirt of a family drawn with equal odds (blue, red,
green, dark navy), and the cluttered and hard sequences a background drawn from
:data:`BACKGROUNDS`.

>>> plan = plan_sequence("report", "cmu_003_01", "dense")
>>> plan.name, plan.level
('cmu_003_01_dense', 'dense')
"""

from __future__ import annotations

from dataclasses import dataclass, field
import zlib

import numpy as np

__all__ = ["SPLITS", "TUNING_MOTIONS", "REPORT_MOTIONS", "REPORT_RESERVE", "SPLIT_LEVELS", "SHIRT_FAMILIES", "BACKGROUNDS",
           "VIEW_ODDS",
           "SequencePlan", "plan_sequence", "split_motions"]

TUNING_MOTIONS = (
    "cmu_002_01", "cmu_002_04", "cmu_002_06", "cmu_002_10", "cmu_005_03", "cmu_006_15", "cmu_007_12",
    "cmu_002_05", "cmu_005_02", "cmu_005_12", "cmu_006_02", "cmu_007_01", "cmu_002_03",
    "cmu_131_01_native31", "cmu_61_01_salsa_follow",
)
"""Clips that may be tuned on: the tracker's acceptance clips (002_05, 005_02, 005_12, 006_02,
007_01), the other packaged clips and seven more (walks, a jump, bending, washing, dance turns,
a basketball shot)."""

REPORT_MOTIONS = (
    "cmu_003_01", "cmu_002_08", "cmu_005_05", "cmu_006_04", "cmu_007_05", "cmu_003_02", "cmu_005_07",
    "cmu_006_07", "cmu_002_02", "cmu_005_13",
)
"""The report split's clips: walks (two over uneven terrain, by a subject not in the tuning
split), swordplay, modern dance, basketball."""

REPORT_RESERVE = (
    "cmu_005_01", "cmu_005_06", "cmu_005_08", "cmu_005_09", "cmu_005_11", "cmu_005_14", "cmu_005_15",
    "cmu_006_01", "cmu_006_03", "cmu_006_05", "cmu_006_08", "cmu_006_09", "cmu_007_02", "cmu_007_03",
)
"""More clips that are never tuned on (``--motions all`` adds them to the report split)."""

SPLITS = ("tuning", "report")
SPLIT_LEVELS = ("clean", "cluttered", "dense", "hard")

SHIRT_FAMILIES = ("blue", "red", "green", "navy")
"""Shirt colour families, drawn with equal odds (the shade within a family by the scene's seed)."""

BACKGROUNDS = ("room", "photo", "mixed")
"""Backgrounds of the cluttered and hard sequences (``SceneConfig.background``), equal odds:
procedural room clutter, real photographs, dense clutter with framed photographs."""

VIEW_ODDS = (("front", 0.6, (-30.0, 30.0)), ("side", 0.25, (60.0, 110.0)), ("back", 0.15, (150.0, 210.0)))
"""(view, probability, facing range in degrees): the initial facing of a sequence; a side view
turns to the subject's left or right with equal odds."""


@dataclass(frozen=True)
class SequencePlan:
    """One sequence of a split: its folder name, clip, level, seed and scene settings."""

    name: str
    motion: str
    """Clip stem (``cmu_003_01``): the file is ``<mocap folder>/<motion>.bvh``."""
    level: str
    seed: int
    view: str
    """``front``, ``side`` or ``back``: the initial facing drawn."""
    settings: dict = field(default_factory=dict)
    """:class:`~torchmocap.synth.scene_config.SceneConfig` overrides (facing, start, travel, ...)."""


def split_motions(split: str, count: int | None = None, reserve: bool = False) -> tuple[str, ...]:
    """The first ``count`` clips of ``split`` (None: all), plus the reserve for ``report``."""
    if split not in SPLITS:
        raise ValueError(f"unknown split {split!r} (known: {', '.join(SPLITS)})")
    motions = TUNING_MOTIONS if split == "tuning" else REPORT_MOTIONS + (REPORT_RESERVE if reserve else ())
    return motions if count is None else motions[:count]


def plan_sequence(split: str, motion: str, level: str, clip_seconds: float | None = None,
                  seconds: float = 5.0) -> SequencePlan:
    """The sequence of ``motion`` at ``level`` in ``split``, everything drawn from one seed.

    clip_seconds: the clip's length; when longer than ``seconds`` the start is drawn uniformly
        over the clip's first part (after 0.1 s: some clips open with a T-pose lead-in).
    """
    if split not in SPLITS:
        raise ValueError(f"unknown split {split!r} (known: {', '.join(SPLITS)})")
    seed = zlib.crc32(f"{split}/{motion}/{level}".encode()) % 100000
    rng = np.random.default_rng(np.random.SeedSequence([seed, 7]))
    odds = np.array([p for _, p, _ in VIEW_ODDS])
    k = int(rng.choice(len(VIEW_ODDS), p=odds / odds.sum()))
    view, _, (lo, hi) = VIEW_ODDS[k]
    facing = float(rng.uniform(lo, hi))
    if view == "side" and rng.random() < 0.5:
        facing = -facing
    slack = 0.0 if clip_seconds is None else max(0.0, clip_seconds - seconds - 0.1)
    start = 0.1 + float(rng.uniform(0.0, slack)) if slack > 0 else 0.0
    shirt = SHIRT_FAMILIES[int(rng.integers(len(SHIRT_FAMILIES)))]
    settings = dict(facing_deg=round(facing, 2), start_s=round(start, 3), travel="keep", randomise_body=True,
                    shirt_family=shirt)
    if level in ("cluttered", "hard"):  # dense has its own background
        settings["background"] = BACKGROUNDS[int(rng.integers(len(BACKGROUNDS)))]
    return SequencePlan(f"{motion}_{level}", motion, level, seed, view, settings)
