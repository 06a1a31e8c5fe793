"""Recorded stereo sequences (docs/formats.md §1): the reader the tracker and the evaluation use.

A sequence is a folder::

    SEQ/calib.yaml                 OpenCV FileStorage: image_width, image_height, K1, D1, K2, D2, R, T
    SEQ/left/000000.png ...        and SEQ/right/000000.png ...  (or SEQ/left.mp4 + SEQ/right.mp4)
    SEQ/subject.yaml               optional body measurements (mm)
    SEQ/meta.yaml                  optional: fps, and for synthetic scenes the scene settings
    SEQ/truth/joints.csv           optional: frame,joint,x_mm,y_mm,z_mm   (left camera frame)
    SEQ/truth/poses.csv            optional: frame,<dof names>
    SEQ/truth/rig.csv              optional: frame, T_cam_world of the left camera (moving rigs)

Images are delivered as RGB uint8 ``[H, W, 3]``. The files of ``left/`` and ``right/`` are
paired by the frame number in their names (:mod:`torchmocap.sources.numbering`). Problems that
make a sequence unusable (missing calibration, a gap in the numbering or a frame in one camera
only, images whose size is not the calibrated one, images without colour) raise one
:class:`SequenceError` naming the file; a single unreadable frame (or, with ``allow_gaps``, a
number without its file) gives a warning naming the file and a :class:`Frame` with
``missing=True``.
"""
from __future__ import annotations

import csv
import struct
import warnings
from pathlib import Path
from typing import Iterator

import cv2
import numpy as np

from torchmocap.body import JOINT_NAMES
from torchmocap.schema import read_yaml
from torchmocap.sources.base import (Frame, SequenceError, decoded_frame_count, load_rig, load_subject_or_default,
                                     require_colour, warn_frame)
from torchmocap.sources.numbering import FramePairs, pair_by_number

__all__ = ["SequenceError", "Frame", "Sequence", "open_sequence", "IMAGE_SUFFIXES"]

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".ppm", ".tif", ".tiff")
_VIDEO_NAMES = ("left.mp4", "right.mp4")


def _png_size(path: Path) -> tuple[int, int] | None:
    """(width, height) from a PNG's IHDR chunk, None when the header is not a PNG's."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(24)
    except OSError:
        return None
    if len(head) < 24 or head[:8] != b"\x89PNG\r\n\x1a\n" or head[12:16] != b"IHDR":
        return None
    w, h = struct.unpack(">II", head[16:24])
    return int(w), int(h)


class _ImageFolders:
    def __init__(self, ldir: Path, rdir: Path, pairs: FramePairs):
        self.dirs = (ldir, rdir)
        self.numbers, self.left, self.right = pairs.numbers, pairs.left, pairs.right

    def __len__(self) -> int:
        return len(self.left)

    @staticmethod
    def _read(path: Path) -> np.ndarray | None:
        img = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if img is None:
            return None
        return np.ascontiguousarray(img[..., ::-1])

    def read(self, i: int):
        """-> (left, right, problem message or None)."""
        out, problems = [], []
        for folder, path in zip(self.dirs, (self.left[i], self.right[i])):
            img = None if path is None else self._read(path)
            if path is None:
                problems.append(f"{folder}: no image numbered {self.numbers[i]} (a gap in the numbering)")
            elif img is None:
                problems.append(f"{path}: unreadable image")
            out.append(img)
        return out[0], out[1], "; ".join(problems) or None

    def sizes(self, side: int):
        for path in (self.left, self.right)[side]:
            if path is not None:
                yield path, _png_size(path) if path.suffix.lower() == ".png" else None

    def check_colour(self) -> None:
        for folder, files in zip(self.dirs, (self.left, self.right)):
            present = [p for p in files if p is not None]
            require_colour(lambda i: self._read(present[i]), len(present), str(folder))


class _Videos:
    def __init__(self, left: Path, right: Path):
        self.paths = (left, right)
        self.caps = []
        counts = []
        for p in self.paths:
            cap = cv2.VideoCapture(str(p))
            if not cap.isOpened():
                raise SequenceError(f"{p}: cannot open the video")
            self.caps.append(cap)
            counts.append(decoded_frame_count(cap, p))
        self.counts = counts
        self.size = [(int(c.get(cv2.CAP_PROP_FRAME_WIDTH)), int(c.get(cv2.CAP_PROP_FRAME_HEIGHT))) for c in self.caps]
        self.fps = self.caps[0].get(cv2.CAP_PROP_FPS)
        self._next = 0

    def __len__(self) -> int:
        return self.counts[0]

    def read(self, i: int):
        if i != self._next:
            for cap in self.caps:
                cap.set(cv2.CAP_PROP_POS_FRAMES, i)
        out, problems = [], []
        for p, cap in zip(self.paths, self.caps):
            ok, img = cap.read()
            if not ok or img is None:
                problems.append(f"{p}: frame {i} unreadable")
                out.append(None)
            else:
                out.append(np.ascontiguousarray(img[..., ::-1]))
        self._next = i + 1
        return out[0], out[1], "; ".join(problems) or None

    def check_colour(self) -> None:
        for p, cap in zip(self.paths, self.caps):
            def read(i: int, cap=cap):
                cap.set(cv2.CAP_PROP_POS_FRAMES, i)
                ok, img = cap.read()
                return np.ascontiguousarray(img[..., ::-1]) if ok and img is not None else None
            require_colour(read, self.counts[0], str(p))
            cap.set(cv2.CAP_PROP_POS_FRAMES, 0)
        self._next = 0

    def close(self):
        for cap in self.caps:
            cap.release()


class Sequence:
    """An opened sequence folder. Build with :func:`open_sequence`.

    Attributes:
        path: the folder.
        rig: :class:`torchmocap.geometry.camera.StereoRig` from ``calib.yaml`` (float64).
        subject: :class:`torchmocap.body.SubjectMeasurements` (``subject.yaml`` or defaults).
        fps: frames per second (``meta.yaml``, else the video's, else 30).
        meta: the ``meta.yaml`` mapping ({} when absent).
        num_frames: number of stereo frames (of a video: the frames it decodes).
        frame_numbers: the number in the file names of each frame (image folders; for videos
            0, 1, ...).
    """

    def __init__(self, path: Path, rig, subject, fps: float, meta: dict, source):
        self.path = path
        self.rig = rig
        self.subject = subject
        self.fps = float(fps)
        self.meta = meta
        self._source = source
        self._truth_joints = None
        self._truth_poses = None
        self._truth_rig = None

    @property
    def num_frames(self) -> int:
        return len(self._source)

    @property
    def frame_numbers(self) -> list[int]:
        return list(getattr(self._source, "numbers", range(self.num_frames)))

    def __len__(self) -> int:
        return self.num_frames

    @property
    def image_size(self) -> tuple[int, int]:
        """(width, height) in pixels."""
        return self.rig.width, self.rig.height

    def __getitem__(self, i: int) -> Frame:
        n = self.num_frames
        if i < 0:
            i += n
        if not 0 <= i < n:
            raise IndexError(f"frame {i} out of range (sequence has {n} frames)")
        left, right, problem = self._source.read(i)
        if problem is None:
            for img, side in ((left, "left"), (right, "right")):
                if img.shape[1] != self.rig.width or img.shape[0] != self.rig.height:
                    where = self._source.left[i] if side == "left" and isinstance(self._source, _ImageFolders) else \
                        self._source.right[i] if isinstance(self._source, _ImageFolders) else f"{side} video frame {i}"
                    raise SequenceError(f"{where}: image is {img.shape[1]}x{img.shape[0]}, but "
                                        f"{self.path / 'calib.yaml'} says {self.rig.width}x{self.rig.height}")
            return Frame(i, i / self.fps, left, right, False)
        warn_frame(f"{problem}: frame {i} is marked missing")
        return Frame(i, i / self.fps, None, None, True)

    def frames(self, start: int = 0, stop: int | None = None, step: int = 1) -> Iterator[Frame]:
        """Yield :class:`Frame` objects in order (``start``, ``stop``, ``step`` as in ``range``)."""
        stop = self.num_frames if stop is None else min(stop, self.num_frames)
        for i in range(start, stop, step):
            yield self[i]

    def __iter__(self) -> Iterator[Frame]:
        return self.frames()

    # -- ground truth ---------------------------------------------------------------------

    @property
    def truth_joint_names(self) -> tuple[str, ...]:
        return tuple(JOINT_NAMES)

    @property
    def truth_joints_mm(self) -> np.ndarray | None:
        """``[T, 11, 3]`` float64 joint positions (left camera frame, mm), NaN where a frame or
        joint is absent from ``truth/joints.csv``; None without that file."""
        if self._truth_joints is None:
            path = self.path / "truth" / "joints.csv"
            if not path.is_file():
                return None
            names = self.truth_joint_names
            col = {n: i for i, n in enumerate(names)}
            out = np.full((self.num_frames, len(names), 3), np.nan)
            with open(path, newline="") as fh:
                reader = csv.DictReader(fh)
                need = {"frame", "joint", "x_mm", "y_mm", "z_mm"}
                if reader.fieldnames is None or not need.issubset(reader.fieldnames):
                    raise SequenceError(f"{path}: expected the header frame,joint,x_mm,y_mm,z_mm, "
                                        f"got {','.join(reader.fieldnames or [])}")
                for line, row in enumerate(reader, start=2):
                    j = col.get(row["joint"])
                    if j is None:
                        continue  # extra joints (legs) are not part of the 11
                    try:
                        f = int(row["frame"])
                        xyz = (float(row["x_mm"]), float(row["y_mm"]), float(row["z_mm"]))
                    except (TypeError, ValueError):
                        raise SequenceError(f"{path}: line {line} is not a number") from None
                    if 0 <= f < self.num_frames:
                        out[f, j] = xyz
            self._truth_joints = out
        return self._truth_joints

    @property
    def truth_poses(self) -> tuple[list[str], np.ndarray] | None:
        """``(dof_names, [T, D] float64)`` from ``truth/poses.csv`` (rad, root translation mm);
        rows absent from the file are NaN. None without that file."""
        if self._truth_poses is None:
            path = self.path / "truth" / "poses.csv"
            if not path.is_file():
                return None
            with open(path, newline="") as fh:
                reader = csv.reader(fh)
                header = next(reader, None)
                if not header or header[0] != "frame":
                    raise SequenceError(f"{path}: expected a header frame,<dof names>")
                names = [h for h in header[1:] if h != "time_s"]
                cols = [i for i, h in enumerate(header) if i > 0 and h != "time_s"]
                out = np.full((self.num_frames, len(names)), np.nan)
                for line, row in enumerate(reader, start=2):
                    if not row:
                        continue
                    try:
                        f = int(row[0])
                        vals = [float(row[i]) for i in cols]
                    except (IndexError, ValueError):
                        raise SequenceError(f"{path}: line {line} is malformed") from None
                    if 0 <= f < self.num_frames:
                        out[f] = vals
            self._truth_poses = (names, out)
        return self._truth_poses

    @property
    def truth_rig_poses(self) -> np.ndarray | None:
        """``[T, 4, 4]`` T_cam_world of the left camera per frame (world = the rig's rest
        frame) from ``truth/rig.csv``; None without that file (a static rig)."""
        if self._truth_rig is None:
            path = self.path / "truth" / "rig.csv"
            if not path.is_file():
                return None
            data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
            out = np.tile(np.eye(4), (self.num_frames, 1, 1))
            for row in data:
                f = int(row[0])
                if 0 <= f < self.num_frames:
                    out[f, :3, :3] = row[1:10].reshape(3, 3)
                    out[f, :3, 3] = row[10:13]
            self._truth_rig = out
        return self._truth_rig

    def __fspath__(self) -> str:
        return str(self.path)

    def close(self) -> None:
        if isinstance(self._source, _Videos):
            self._source.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __repr__(self) -> str:
        return (f"Sequence({str(self.path)!r}, frames={self.num_frames}, fps={self.fps:g}, "
                f"size={self.rig.width}x{self.rig.height})")


def _list_images(folder: Path) -> list[Path]:
    """The image files of a folder; hidden ones (``.name``, e.g. macOS's ``._000001.png``) are skipped."""
    return sorted(p for p in folder.iterdir()
                  if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES and not p.name.startswith("."))


def open_sequence(path, allow_gaps: bool = False) -> Sequence:
    """Open a sequence folder (docs/formats.md §1) and check it.

    Args:
        path: the folder.
        allow_gaps: a frame number that lacks its image in one or both of left/ and right/ is
            delivered as a missing frame (one warning here, one per frame when read) instead of
            being an error.

    Raises:
        SequenceError: no such folder, missing or bad ``calib.yaml``, no frames, a file name
            without a frame number, a gap in the numbering or a frame in one camera only (unless
            ``allow_gaps``), left and right video frame counts that differ, an image whose size
            is not the calibrated one, images without colour, a bad ``subject.yaml`` or
            ``meta.yaml``.
    """
    path = Path(path)
    if not path.is_dir():
        raise SequenceError(f"{path}: no such sequence folder")
    calib = path / "calib.yaml"
    if not calib.is_file():
        raise SequenceError(f"{calib}: calibration file missing (every sequence needs calib.yaml: "
                            f"image_width, image_height, K1, D1, K2, D2, R, T)")
    rig = load_rig(calib)
    meta: dict = {}
    meta_path = path / "meta.yaml"
    if meta_path.is_file():
        meta = read_yaml(meta_path, SequenceError, "meta") or {}
        if not isinstance(meta, dict):
            raise SequenceError(f"{meta_path}: expected a mapping")
    subject = load_subject_or_default(path / "subject.yaml")
    W, H = rig.width, rig.height
    ldir, rdir = path / "left", path / "right"
    fps = meta.get("fps")
    if ldir.is_dir() or rdir.is_dir():
        for d in (ldir, rdir):
            if not d.is_dir():
                raise SequenceError(f"{d}: folder missing (found the other camera's folder)")
        left, right = _list_images(ldir), _list_images(rdir)
        for d, files in ((ldir, left), (rdir, right)):
            if not files:
                raise SequenceError(f"{d}: no images ({', '.join(IMAGE_SUFFIXES)})")
        pairs = pair_by_number(ldir, rdir, left, right, allow_gaps)
        source = _ImageFolders(ldir, rdir, pairs)
        if gaps := [pairs.numbers[i] for i in pairs.incomplete]:
            lack = "frame number lacks" if len(gaps) == 1 else "frame numbers lack"
            warnings.warn(f"{path}: {len(gaps)} {lack} an image in left/ or right/ (first: {gaps[0]}): "
                          f"those frames are marked missing", UserWarning, stacklevel=2)
        for side in (0, 1):
            checked_one = False
            for p, size in source.sizes(side):
                if size is None:
                    if checked_one:
                        continue  # a non-PNG or corrupt header: checked when the frame is read
                    img = source._read(p)
                    if img is None:
                        continue
                    size = (img.shape[1], img.shape[0])
                checked_one = True
                if size != (W, H):
                    raise SequenceError(f"{p}: image is {size[0]}x{size[1]}, but {calib} says {W}x{H}")
    elif all((path / n).is_file() for n in _VIDEO_NAMES):
        source = _Videos(path / _VIDEO_NAMES[0], path / _VIDEO_NAMES[1])
        if source.counts[0] != source.counts[1]:
            raise SequenceError(f"{path}: left.mp4 has {source.counts[0]} frames but right.mp4 has "
                                f"{source.counts[1]}")
        for p, size in zip(source.paths, source.size):
            if size != (W, H):
                raise SequenceError(f"{p}: video is {size[0]}x{size[1]}, but {calib} says {W}x{H}")
        if fps is None and source.fps and source.fps > 0:
            fps = source.fps
        if source.counts[0] == 0:
            raise SequenceError(f"{source.paths[0]}: no frame decodes")
    else:
        raise SequenceError(f"{path}: no frames: expected left/*.png and right/*.png, "
                            f"or left.mp4 and right.mp4")
    source.check_colour()
    if fps is None:
        fps = 30.0
    try:
        fps = float(fps)
        if not fps > 0:
            raise ValueError
    except (TypeError, ValueError):
        raise SequenceError(f"{meta_path}: key 'fps' must be a positive number, got {meta.get('fps')!r}") from None
    return Sequence(path, rig, subject, fps, meta, source)
