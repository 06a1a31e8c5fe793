"""Procedural motions for tests and demos, written directly in the body model's DOFs.

Each motion is a smooth function of time: sinusoids and minimum-jerk transitions, faded in
from and out to the rest pose, plus a little root sway (translation, turn, lean) and idle head
motion. The person stands ``distance_mm`` in front of the left camera (root translation in the
camera frame, as the body model defines it) and faces it at rest. Angles follow
``torchmocap/body/skeleton.py``: shoulder flex > 0 lifts the arm forward, abduction > 0 lifts
it sideways, rotation turns it about its own axis, elbow > 0 bends; root_yaw > 0 turns the
subject to its left. Results are clamped to the joint limits (and designed to lie inside).

``seed=None`` gives the canonical motion; an integer seed varies amplitudes, rates, phases and
reach targets reproducibly (numpy Generator).
"""
from __future__ import annotations

import math
from typing import Callable

import numpy as np
import torch

from torchmocap.body.skeleton import SKELETONS

__all__ = ["PROCEDURAL_MOTIONS", "list_procedural", "procedural_motion"]


def _min_jerk(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x ** 3 * (10 - 15 * x + 6 * x ** 2)


class _Ctx:
    """Time base, random variations and a DOF table being filled."""

    def __init__(self, seconds: float, fps: float, seed: int | None, dofs):
        self.n = max(1, int(round(seconds * fps)))
        self.t = np.arange(self.n) / fps
        self.seconds = seconds
        self.rng = np.random.default_rng(seed) if seed is not None else None
        self.names = [d.name for d in dofs]
        self.lower = np.array([d.lower for d in dofs])
        self.upper = np.array([d.upper for d in dofs])
        self.q = np.tile(np.array([d.rest for d in dofs], dtype=np.float64), (self.n, 1))
        self.rest = self.q[0].copy()
        # fade in from rest / out to rest at the ends (shorter clips fade faster)
        ramp = min(0.8, seconds / 4.0)
        self.env = _min_jerk(self.t / ramp) * _min_jerk((seconds - self.t) / ramp) if ramp > 0 else np.ones(self.n)

    def var(self, nominal: float, rel: float = 0.15) -> float:
        """``nominal`` varied by up to +-rel (relative) when seeded."""
        if self.rng is None:
            return nominal
        return nominal * (1.0 + rel * (2.0 * self.rng.random() - 1.0))

    def phase(self) -> float:
        return 0.0 if self.rng is None else float(self.rng.uniform(0, 2 * math.pi))

    def set(self, name: str, value) -> None:
        if name in self.names:
            self.q[:, self.names.index(name)] = value

    def add(self, name: str, value) -> None:
        if name in self.names:
            self.q[:, self.names.index(name)] += value

    def blend(self, name: str, target) -> None:
        """rest + envelope * (target - rest)."""
        if name in self.names:
            i = self.names.index(name)
            self.q[:, i] = self.rest[i] + self.env * (np.asarray(target) - self.rest[i])

    def sin(self, hz: float, phase: float = 0.0) -> np.ndarray:
        return np.sin(2 * math.pi * hz * self.t + phase)


def _sway(c: _Ctx, distance_mm: float) -> None:
    c.set("root_tz", distance_mm)
    c.add("root_tx", c.var(15.0, 0.5) * c.sin(c.var(0.23), c.phase()))
    c.add("root_tz", c.var(20.0, 0.5) * c.sin(c.var(0.17), 1.0 + c.phase()))
    c.add("root_ty", c.var(4.0, 0.5) * c.sin(c.var(0.31), 2.0 + c.phase()))
    c.add("root_yaw", c.var(0.04, 0.5) * c.sin(c.var(0.19), c.phase()))
    c.add("root_pitch", c.var(0.02, 0.5) * c.sin(c.var(0.27), 0.5 + c.phase()))
    c.add("root_roll", c.var(0.015, 0.5) * c.sin(c.var(0.21), 1.5 + c.phase()))
    c.add("neck_yaw", c.var(0.08, 0.5) * c.sin(c.var(0.13), c.phase()))
    c.add("neck_pitch", c.var(0.04, 0.5) * c.sin(c.var(0.29), c.phase()))
    c.add("neck_roll", c.var(0.03, 0.5) * c.sin(c.var(0.23), c.phase()))
    for side in ("left", "right"):  # idle arm drift
        c.add(f"{side}_shoulder_flex", 0.04 * c.sin(0.2, c.phase()))
        c.add(f"{side}_elbow", 0.05 + 0.04 * c.sin(0.25, c.phase()))


def _wave(c: _Ctx) -> None:
    side = "right" if c.rng is None or c.rng.random() < 0.7 else "left"
    hz = c.var(1.8, 0.2)
    c.blend(f"{side}_shoulder_abd", c.var(1.25, 0.12))
    c.blend(f"{side}_shoulder_flex", c.var(0.3, 0.3))
    c.blend(f"{side}_shoulder_rot", c.var(1.35, 0.08))
    c.blend(f"{side}_elbow", c.var(1.5, 0.1) + c.var(0.35, 0.2) * c.sin(hz, c.phase()) * _min_jerk(c.t / 1.0))
    c.add("neck_roll", 0.05 * c.env * (1 if side == "left" else -1))


def _punch(c: _Ctx) -> None:
    period = c.var(0.9, 0.15)  # one punch per arm per period, alternating
    guard = {"shoulder_flex": 0.55, "shoulder_abd": 0.25, "shoulder_rot": -0.2, "elbow": 2.1}
    strike = {"shoulder_flex": 1.5, "shoulder_abd": 0.1, "shoulder_rot": -0.4, "elbow": 0.1}
    twist = np.zeros(c.n)
    for k, side in enumerate(("right", "left")):
        # pulse in [0, 1]: extend in 30% of the period (~0.27 s), retract in the next 30%
        ph = ((c.t / period) + 0.5 * k) % 1.0
        ext = _min_jerk(ph / 0.3) * (1 - _min_jerk((ph - 0.3) / 0.3))
        ext = ext * _min_jerk((c.t - 0.5) / 0.4)  # take the guard first
        for dof in guard:
            c.blend(f"{side}_{dof}", guard[dof] + ext * (strike[dof] - guard[dof]))
        twist += (1 if side == "right" else -1) * ext
    c.add("root_yaw", c.var(0.18, 0.3) * twist * c.env)


def _reach(c: _Ctx) -> None:
    """Arms take turns reaching to targets (flex, abd, rot, elbow) and back, min-jerk."""
    rng = c.rng or np.random.default_rng(12345)  # canonical targets when unseeded
    move, hold = c.var(1.0, 0.2), c.var(0.4, 0.3)
    cycle = move + hold + 0.3  # the next reach (other arm) starts while this one returns
    dofs = ("shoulder_flex", "shoulder_abd", "shoulder_rot", "elbow")
    t0, k = min(0.4, c.seconds / 8), 0
    while t0 < c.seconds:
        side = ("right", "left")[k % 2]
        goal = np.array([rng.uniform(0.7, 1.8), rng.uniform(0.0, 0.7), rng.uniform(-0.5, 0.4),
                         rng.uniform(0.1, 0.9)])
        prof = _min_jerk((c.t - t0) / move) * (1 - _min_jerk((c.t - t0 - move - hold) / move)) * c.env
        for j, dof in enumerate(dofs):
            i = c.names.index(f"{side}_{dof}")
            c.q[:, i] += prof * (goal[j] - c.rest[i])
        c.add("root_pitch", 0.12 * prof)
        c.add("root_yaw", (0.1 if side == "right" else -0.1) * prof)
        t0 += cycle
        k += 1


def _arm_circles(c: _Ctx) -> None:
    hz = c.var(0.8, 0.2)
    r = c.var(0.35, 0.2)
    ph = c.phase()
    for side in ("left", "right"):
        c.blend(f"{side}_shoulder_abd", c.var(1.35, 0.1) + r * np.cos(2 * math.pi * hz * c.t + ph))
        c.blend(f"{side}_shoulder_flex", 0.25 + r * np.sin(2 * math.pi * hz * c.t + ph))
        c.blend(f"{side}_elbow", 0.12)
        c.blend(f"{side}_shoulder_rot", 0.0)


def _turn(c: _Ctx) -> None:
    period = max(c.var(6.0, 0.2), min(c.seconds, 8.0))
    amp = c.var(1.45, 0.1)  # ~80 deg each way: side views
    yaw = amp * np.sin(2 * math.pi * c.t / period)
    c.add("root_yaw", c.env * yaw)
    c.add("neck_yaw", -0.25 * c.env * yaw)  # keeps half an eye on the camera
    swing = c.sin(0.9, c.phase())
    c.add("left_shoulder_flex", 0.15 * swing * c.env)
    c.add("right_shoulder_flex", -0.15 * swing * c.env)
    c.add("left_elbow", 0.15 * c.env)
    c.add("right_elbow", 0.15 * c.env)


_debug_unclipped: list | None = None  # tests set a list here to see the values before clamping

PROCEDURAL_MOTIONS: dict[str, Callable[[_Ctx], None]] = {
    "wave": _wave, "punch": _punch, "reach": _reach, "arm_circles": _arm_circles, "turn": _turn,
}


def list_procedural() -> list[str]:
    """Names accepted by :func:`procedural_motion` (and ``load_motion("procedural:NAME")``)."""
    return list(PROCEDURAL_MOTIONS)


def procedural_motion(name: str, seconds: float = 4.0, fps: float = 30.0, seed: int | None = None,
                      kind: str = "upper17", distance_mm: float = 2500.0):
    """``q [T, D]`` float32 torch tensor (rad; root translation mm, left camera frame),
    T = round(seconds * fps), DOF order of ``BodyModel(kind).dof_names``."""
    if name not in PROCEDURAL_MOTIONS:
        raise ValueError(f"unknown procedural motion {name!r} (known: {', '.join(PROCEDURAL_MOTIONS)})")
    if kind not in SKELETONS:
        raise ValueError(f"unknown body model {kind!r} (known: {', '.join(SKELETONS)})")
    if not (seconds > 0 and fps > 0):
        raise ValueError(f"seconds and fps must be positive, got {seconds}, {fps}")
    dofs = SKELETONS[kind].dofs
    c = _Ctx(float(seconds), float(fps), seed, dofs)
    PROCEDURAL_MOTIONS[name](c)
    _sway(c, distance_mm)
    if _debug_unclipped is not None:
        _debug_unclipped.append(c.q.copy())
    q = np.clip(c.q, c.lower, c.upper)
    return torch.as_tensor(q, dtype=torch.float32)
