#!/usr/bin/env python
"""Render one synthetic stereo sequence folder with ground truth (docs/formats.md sections 1, 9).

    python scripts/make_dataset.py --motion procedural:wave --scene cluttered --seconds 10 \
        --seed 1 --out data/wave_cluttered --contact-sheet
    python scripts/make_dataset.py --motion cmu_002_05 --scene hard \
        --seconds 4 --seed 2 --out data/punch_hard --size 640x480 --fps 60

--motion takes procedural:NAME, a .bvh path, or a clip name (cmu_002_05) looked up in the mocap
folder: --mocap-dir, else $TORCHMOCAP_MOCAP_DIR, else the CMU clips packaged with torchmocap
(torchmocap.synth.mocap_data).

Writes SEQ/calib.yaml, SEQ/left/*.png, SEQ/right/*.png, SEQ/subject.yaml, SEQ/meta.yaml (every
scene setting: the same --seed regenerates identical files), SEQ/truth/{joints,poses,rig}.csv,
and with --contact-sheet SEQ/contact_sheet.png. Prints the render time per stereo frame.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from torchmocap.synth.mocap_data import find_clip  # noqa: E402
from torchmocap.synth.scene import SCENE_LEVELS, make_scene  # noqa: E402


def parse_size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--size must look like 320x240, got {text!r}") from None
    if w <= 0 or h <= 0:
        raise argparse.ArgumentTypeError(f"--size must be positive, got {text!r}")
    return w, h


def resolve_motion(spec: str, mocap_dir=None) -> str:
    """``spec`` as :func:`~torchmocap.synth.motion.load_motion` takes it: procedural:NAME and
    paths as they are; a bare clip name (no folder, no such file) -> its file in the mocap
    folder (:func:`torchmocap.synth.mocap_data.find_clip`)."""
    if spec.startswith("procedural:") or Path(spec).exists() or Path(spec).name != spec:
        return spec
    return str(find_clip(spec, mocap_dir))


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--motion", required=True, help="procedural:NAME (wave, punch, reach, arm_circles, turn), "
                   "a .bvh file, or a clip name of the mocap folder (e.g. cmu_002_05)")
    p.add_argument("--mocap-dir", type=Path, default=None,
                   help="folder of .bvh clips for --motion NAME "
                   "(default $TORCHMOCAP_MOCAP_DIR, else the packaged clips)")
    p.add_argument("--scene", default="clean", choices=SCENE_LEVELS, help="scene level (default clean)")
    p.add_argument("--seconds", type=float, default=10.0, help="clip length (BVH: at most the clip)")
    p.add_argument("--seed", type=int, default=0, help="scene seed (clutter, distractors, noise, rig path)")
    p.add_argument("--motion-seed", type=int, default=None, help="variation of a procedural motion")
    p.add_argument("--out", required=True, type=Path, help="sequence folder to write")
    p.add_argument("--size", type=parse_size, default=(320, 240), help="WIDTHxHEIGHT (320x240 or 640x480)")
    p.add_argument("--fps", type=float, default=30.0, help="frame rate (30 or 60)")
    p.add_argument("--contact-sheet", action="store_true", help="also write SEQ/contact_sheet.png")
    p.add_argument("--sheet-frames", type=int, default=6, help="frames on the contact sheet")
    p.add_argument("--quiet", action="store_true")
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    w, h = args.size
    if args.seconds <= 0 or args.fps <= 0:
        print("error: --seconds and --fps must be positive", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    marks = {}

    def progress(i, n):
        if i == 0:
            marks["first"] = time.perf_counter()
        if not args.quiet and (i + 1) % max(1, n // 10) == 0:
            print(f"  frame {i + 1}/{n}", flush=True)

    try:
        motion = resolve_motion(args.motion, args.mocap_dir)
        out = make_scene(motion, args.scene, args.seconds, args.seed, args.out, w, h, args.fps,
                         motion_seed=args.motion_seed, progress=progress,
                         contact_sheet_frames=args.sheet_frames if args.contact_sheet else 0)
    except (ValueError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    total = time.perf_counter() - t0
    n = len(list((out / "left").glob("*.png")))
    render = time.perf_counter() - marks.get("first", t0)
    print(f"{out}: {n} stereo frames {w}x{h} @ {args.fps:g} Hz, level {args.scene}, seed {args.seed}; "
          f"{total:.1f} s in all, {render / max(n, 1) * 1000:.0f} ms per stereo frame (render + write)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
