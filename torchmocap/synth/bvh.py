"""Biovision Hierarchy (BVH) motion files: a small, strict-but-forgiving parser and a
vectorised forward kinematics over all frames.

Format (as written by MotionBuilder, iClone, CMU's converters, DAZ, Blender)::

    HIERARCHY
    ROOT name { OFFSET x y z  CHANNELS n c1 .. cn  JOINT name { ... }  End Site { OFFSET x y z } }
    MOTION
    Frames: T
    Frame Time: dt
    <T lines of n_channels numbers>

Conventions used here (those of the Biovision spec and of Blender's importer):

* Each joint's local transform is ``M = Trans(offset + p) @ R_c1 @ R_c2 @ R_c3`` where ``p`` is
  the joint's position channels (zero when it has none) and ``R_ci`` are the rotation channels
  in the order the file lists them (degrees, right-handed, column vectors: a point is first
  rotated by the LAST listed channel). ``position_mode="replace"`` treats the position
  channels as the full local translation instead (some exporters write 6-channel non-root
  joints that way: then a channel value equals the offset at rest).
* Position channels and rotation channels may be interleaved in any order; only the relative
  order of the rotation channels matters for the rotation.
* End Sites become extra joints without channels, named ``<parent>_EndSite`` (``is_end_site``).
* Several ROOTs are allowed (each has parent -1).

Everything is numpy float64; :meth:`BvhMotion.global_positions` returns ``[T, J, 3]`` in the
file's units and axes. Loops run over tree depth, never over frames.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
import re

import numpy as np

from torchmocap.geometry.rotations import euler_to_matrix

__all__ = ["BvhError", "BvhMotion", "load_bvh", "parse_bvh"]

_POS = ("Xposition", "Yposition", "Zposition")
_ROT = ("Xrotation", "Yrotation", "Zrotation")
_CANON = {c.lower(): c for c in _POS + _ROT}


class BvhError(ValueError):
    """A malformed BVH file; the message names the file (when known) and the problem."""


@dataclass
class BvhMotion:
    """A parsed BVH file.

    joint_names: J names (End Sites included, named ``<parent>_EndSite``).
    parents: J parent indices, -1 for roots; parents always precede children.
    offsets: [J, 3] local offsets (file units).
    channels: per joint a tuple of canonical channel names (``Xposition`` .. ``Zrotation``).
    frames: [T, n_channels] channel values (positions in file units, rotations in degrees),
        columns in the order the joints (file order) and their channels appear.
    frame_time_s: seconds per frame.
    """

    joint_names: list[str]
    parents: list[int]
    offsets: np.ndarray
    channels: list[tuple[str, ...]]
    frames: np.ndarray
    frame_time_s: float
    is_end_site: list[bool] = field(default_factory=list)
    source: str = "<string>"
    position_mode: str = "add"

    def __post_init__(self) -> None:
        self.offsets = np.asarray(self.offsets, dtype=np.float64).reshape(-1, 3)
        self.frames = np.asarray(self.frames, dtype=np.float64)
        if self.frames.ndim == 1:
            self.frames = self.frames[None]
        self.parents = [int(p) for p in self.parents]
        self.channels = [tuple(_canon(c, self.source) for c in ch) for ch in self.channels]
        if not self.is_end_site:
            self.is_end_site = [False] * len(self.joint_names)
        J = len(self.joint_names)
        if not (len(self.parents) == len(self.channels) == len(self.is_end_site) == J
                and self.offsets.shape[0] == J):
            raise BvhError(f"{self.source}: inconsistent joint table lengths")
        for j, p in enumerate(self.parents):
            if p >= j or p < -1:
                raise BvhError(f"{self.source}: joint {self.joint_names[j]!r} has parent index "
                               f"{p}; parents must precede children")
        n_ch = sum(len(c) for c in self.channels)
        if self.frames.shape[1] != n_ch:
            raise BvhError(f"{self.source}: frames have {self.frames.shape[1]} columns, "
                           f"the hierarchy declares {n_ch} channels")
        if self.position_mode not in ("add", "replace"):
            raise BvhError(f"position_mode must be 'add' or 'replace', got {self.position_mode!r}")
        starts = np.cumsum([0] + [len(c) for c in self.channels])
        self.channel_start = [int(s) for s in starts[:-1]]

    # ------------------------------------------------------------------ basics
    @property
    def n_frames(self) -> int:
        return int(self.frames.shape[0])

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    @property
    def fps(self) -> float:
        return 1.0 / self.frame_time_s

    def joint_index(self, name: str) -> int:
        try:
            return self.joint_names.index(name)
        except ValueError:
            raise KeyError(f"{self.source}: no joint named {name!r}") from None

    def children(self, j: int) -> list[int]:
        return [k for k, p in enumerate(self.parents) if p == j]

    def depths(self) -> np.ndarray:
        d = np.zeros(self.n_joints, dtype=np.int64)
        for j, p in enumerate(self.parents):
            d[j] = 0 if p < 0 else d[p] + 1
        return d

    def select_frames(self, index) -> "BvhMotion":
        """A copy keeping frames[index] (a slice or index array); frame time unchanged unless
        the slice has a step, which multiplies it."""
        frames = self.frames[index]
        dt = self.frame_time_s
        if isinstance(index, slice) and index.step:
            dt = dt * index.step
        return BvhMotion(list(self.joint_names), list(self.parents), self.offsets.copy(),
                         list(self.channels), frames.copy(), dt, list(self.is_end_site),
                         self.source, self.position_mode)

    # ----------------------------------------------------------------- kinematics
    def local_transforms(self) -> tuple[np.ndarray, np.ndarray]:
        """Local rotation [T, J, 3, 3] and translation [T, J, 3] of every joint (file units)."""
        T, J = self.n_frames, self.n_joints
        R = np.broadcast_to(np.eye(3), (T, J, 3, 3)).copy()
        t = np.broadcast_to(self.offsets, (T, J, 3)).copy()
        # Group joints by their rotation-channel order so each group is one vectorised product.
        groups: dict[tuple[str, ...], tuple[list[int], list[list[int]]]] = {}
        for j, ch in enumerate(self.channels):
            s = self.channel_start[j]
            rot_axes = tuple(c[0] for c in ch if c.endswith("rotation"))
            rot_cols = [s + i for i, c in enumerate(ch) if c.endswith("rotation")]
            pos_cols = {c[0]: s + i for i, c in enumerate(ch) if c.endswith("position")}
            if pos_cols:
                p = np.zeros((T, 3))
                for a, col in pos_cols.items():
                    p[:, "XYZ".index(a)] = self.frames[:, col]
                if self.position_mode == "add":
                    t[:, j] = self.offsets[j] + p
                else:
                    keep = np.array([a not in pos_cols for a in "XYZ"], dtype=np.float64)
                    t[:, j] = self.offsets[j] * keep + p
            if rot_axes:
                js, cols = groups.setdefault(rot_axes, ([], []))
                js.append(j)
                cols.append(rot_cols)
        for axes, (js, cols) in groups.items():
            ang = np.deg2rad(self.frames[:, np.asarray(cols)])  # [T, G, n_axes]
            R[:, js] = euler_to_matrix(ang, "".join(axes))
        return R, t

    def global_transforms(self) -> tuple[np.ndarray, np.ndarray]:
        """Global rotation [T, J, 3, 3] and position [T, J, 3] (file units and axes)."""
        Rl, tl = self.local_transforms()
        Rg = np.empty_like(Rl)
        pg = np.empty_like(tl)
        par = np.asarray(self.parents)
        depth = self.depths()
        for d in range(int(depth.max()) + 1):
            idx = np.nonzero(depth == d)[0]
            if d == 0:
                Rg[:, idx] = Rl[:, idx]
                pg[:, idx] = tl[:, idx]
                continue
            pi = par[idx]
            Rg[:, idx] = Rg[:, pi] @ Rl[:, idx]
            pg[:, idx] = pg[:, pi] + np.einsum("tjab,tjb->tja", Rg[:, pi], tl[:, idx])
        return Rg, pg

    def global_positions(self) -> np.ndarray:
        """Joint positions [T, J, 3] in the file's units and axes (End Sites included)."""
        return self.global_transforms()[1]

    def rest_positions(self) -> np.ndarray:
        """Joint positions [J, 3] of the rest pose (all channels zero)."""
        zero = BvhMotion(list(self.joint_names), list(self.parents), self.offsets, list(self.channels),
                         np.zeros((1, self.frames.shape[1])), self.frame_time_s,
                         list(self.is_end_site), self.source, self.position_mode)
        return zero.global_positions()[0]


def _canon(c: str, source: str) -> str:
    try:
        return _CANON[c.lower()]
    except KeyError:
        raise BvhError(f"{source}: unknown channel {c!r}") from None


def load_bvh(path, position_mode: str = "add") -> BvhMotion:
    """Read a BVH file. Raises :class:`BvhError` naming the file on malformed input."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as e:
        raise BvhError(f"{path}: cannot read ({e})") from e
    return parse_bvh(text, source=str(path), position_mode=position_mode)


_TOKEN = re.compile(r"[{}]|[^\s{}]+")


def parse_bvh(text: str, source: str = "<string>", position_mode: str = "add") -> BvhMotion:
    """Parse BVH text (any line endings, tabs, braces on the same line as names)."""
    m = re.search(r"^\s*MOTION\b", text, flags=re.MULTILINE)
    if m is None:
        raise BvhError(f"{source}: no MOTION section")
    head, motion = text[: m.start()], text[m.end():]
    tokens = _TOKEN.findall(head)
    if not tokens or tokens[0].upper() != "HIERARCHY":
        raise BvhError(f"{source}: file does not start with HIERARCHY")

    names: list[str] = []
    parents: list[int] = []
    offsets: list[list[float]] = []
    channels: list[tuple[str, ...]] = []
    end_site: list[bool] = []
    stack: list[int] = []  # open joints (index), -2 marks an open End Site
    pending: int | None = None  # joint declared, waiting for its "{"
    i = 1
    n = len(tokens)

    def need(k: int, what: str) -> list[str]:
        if i + k > n:
            raise BvhError(f"{source}: hierarchy ends inside {what}")
        return tokens[i: i + k]

    while i < n:
        tok = tokens[i]
        up = tok.upper()
        if up in ("ROOT", "JOINT"):
            (name,) = need(2, up)[1:]
            if up == "JOINT" and not stack:
                raise BvhError(f"{source}: JOINT {name!r} outside any ROOT")
            parent = stack[-1] if stack else -1
            if parent == -2:
                raise BvhError(f"{source}: JOINT {name!r} inside an End Site")
            names.append(name)
            parents.append(parent)
            offsets.append([0.0, 0.0, 0.0])
            channels.append(())
            end_site.append(False)
            pending = len(names) - 1
            i += 2
        elif up == "END":
            need(2, "End Site")
            if not stack or stack[-1] < 0:
                raise BvhError(f"{source}: End Site outside a joint")
            par = stack[-1]
            names.append(f"{names[par]}_EndSite")
            parents.append(par)
            offsets.append([0.0, 0.0, 0.0])
            channels.append(())
            end_site.append(True)
            pending = len(names) - 1
            i += 2
        elif tok == "{":
            if pending is None:
                raise BvhError(f"{source}: unexpected '{{'")
            stack.append(pending)
            pending = None
            i += 1
        elif tok == "}":
            if not stack:
                raise BvhError(f"{source}: unbalanced '}}'")
            stack.pop()
            i += 1
        elif up == "OFFSET":
            vals = need(4, "OFFSET")[1:]
            if not stack:
                raise BvhError(f"{source}: OFFSET outside a joint")
            try:
                offsets[stack[-1]] = [float(v) for v in vals]
            except ValueError:
                raise BvhError(f"{source}: bad OFFSET {vals} for {names[stack[-1]]!r}") from None
            i += 4
        elif up == "CHANNELS":
            (cnt,) = need(2, "CHANNELS")[1:]
            try:
                k = int(cnt)
            except ValueError:
                raise BvhError(f"{source}: bad channel count {cnt!r}") from None
            ch = need(2 + k, "CHANNELS")[2:]
            if not stack or end_site[stack[-1]]:
                raise BvhError(f"{source}: CHANNELS outside a joint")
            channels[stack[-1]] = tuple(_canon(c, source) for c in ch)
            i += 2 + k
        else:
            raise BvhError(f"{source}: unexpected token {tok!r} in HIERARCHY"
                           + (f" (in joint {names[stack[-1]]!r})" if stack else ""))
    if stack or pending is not None:
        raise BvhError(f"{source}: unbalanced braces in HIERARCHY")
    if not names:
        raise BvhError(f"{source}: no joints")

    # MOTION: "Frames: T", "Frame Time: dt", then numbers.
    mf = re.search(r"Frames\s*:\s*(\d+)", motion)
    mt = re.search(r"Frame\s+Time\s*:\s*([-+0-9.eE]+)", motion)
    if mf is None or mt is None:
        raise BvhError(f"{source}: MOTION section lacks 'Frames:' or 'Frame Time:'")
    n_declared = int(mf.group(1))
    try:
        dt = float(mt.group(1))
    except ValueError:
        raise BvhError(f"{source}: bad frame time {mt.group(1)!r}") from None
    if not dt > 0:
        raise BvhError(f"{source}: frame time must be positive, got {dt}")
    body = motion[max(mf.end(), mt.end()):]
    n_ch = sum(len(c) for c in channels)
    try:
        values = np.array(body.split(), dtype=np.float64)
    except ValueError as e:
        raise BvhError(f"{source}: non-numeric value in MOTION data ({e})") from None
    if n_ch == 0:
        frames = np.zeros((n_declared, 0))
    else:
        n_full = values.size // n_ch
        if n_full == 0:
            raise BvhError(f"{source}: no complete frame of {n_ch} values")
        # Keep complete frames only; a file cut short (or with a stray trailing partial line)
        # keeps what it has; extra frames beyond the declared count are dropped.
        n_keep = min(n_full, n_declared) if n_declared > 0 else n_full
        frames = values[: n_keep * n_ch].reshape(n_keep, n_ch)
    if not np.all(np.isfinite(frames)):
        raise BvhError(f"{source}: non-finite values in MOTION data")
    return BvhMotion(names, parents, np.array(offsets), channels, frames, dt, end_site, source,
                     position_mode)
