#!/usr/bin/env python
"""Write the standard synthetic benchmark suite in one call.

    python scripts/make_suite.py --out suite              # the packaged CMU clips (or $TORCHMOCAP_MOCAP_DIR)
    python scripts/make_suite.py --mocap-dir /path/to/mocap --out suite --levels clean,hard --seconds 6

Every ``*.bvh`` in --mocap-dir (default: ``torchmocap.synth.mocap_data.mocap_folder()``) plus
every procedural motion, times every level in --levels, each with a fixed seed derived from its
name (so the suite regenerates identically), each sequence folder with a contact sheet.
SUITE/suite.yaml lists the sequences (name, motion, level, seed, frames). An existing complete
sequence is kept unless --overwrite.
"""
from __future__ import annotations

import argparse
import sys
import time
import zlib
from pathlib import Path

import yaml

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from torchmocap.synth.mocap_data import mocap_folder  # noqa: E402
from torchmocap.synth.motion import list_procedural  # noqa: E402
from torchmocap.synth.scene import SCENE_LEVELS, SceneConfig, load_scene_motion, make_scene  # noqa: E402

from make_dataset import parse_size  # noqa: E402


def suite_entries(mocap_dir: Path | None, levels, procedural=None):
    """(name, motion spec, level, seed) for every motion x level, seeds fixed by the names."""
    motions = []
    if mocap_dir is not None:
        motions += [(p.stem, str(p)) for p in sorted(Path(mocap_dir).glob("*.bvh"))]
    for name in (list_procedural() if procedural is None else procedural):
        motions.append((f"procedural_{name}", f"procedural:{name}"))
    out = []
    for mname, spec in motions:
        for level in levels:
            name = f"{mname}_{level}"
            out.append((name, spec, level, zlib.crc32(name.encode()) % 100000))
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--mocap-dir", type=Path, default=None,
                   help="folder of .bvh files (default $TORCHMOCAP_MOCAP_DIR, else the packaged CMU clips)")
    p.add_argument("--out", required=True, type=Path, help="suite folder")
    p.add_argument("--levels", default=",".join(SCENE_LEVELS), help="comma-separated scene levels")
    p.add_argument("--seconds", type=float, default=10.0, help="clip length (BVH: at most the clip)")
    p.add_argument("--size", type=parse_size, default=(320, 240))
    p.add_argument("--fps", type=float, default=30.0)
    p.add_argument("--procedural", default=None, help="comma-separated procedural motions (default all)")
    p.add_argument("--overwrite", action="store_true", help="re-render sequences that exist")
    args = p.parse_args(argv)
    levels = [s.strip() for s in args.levels.split(",") if s.strip()]
    bad = [lv for lv in levels if lv not in SCENE_LEVELS]
    if bad:
        print(f"error: unknown level(s) {', '.join(bad)} (known: {', '.join(SCENE_LEVELS)})", file=sys.stderr)
        return 2
    try:
        args.mocap_dir = mocap_folder(args.mocap_dir)
    except FileNotFoundError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    procedural = None if args.procedural is None else [s.strip() for s in args.procedural.split(",") if s.strip()]
    entries = suite_entries(args.mocap_dir, levels, procedural)
    args.out.mkdir(parents=True, exist_ok=True)
    w, h = args.size
    index, failed = [], []
    t_all = time.perf_counter()
    motions = {}
    for k, (name, spec, level, seed) in enumerate(entries):
        seq = args.out / name
        done = (seq / "meta.yaml").is_file() and (seq / "contact_sheet.png").is_file()
        t0 = time.perf_counter()
        if done and not args.overwrite:
            status = "kept"
        else:
            try:
                if spec not in motions:  # one retargeting per motion, shared by its levels
                    cfg = SceneConfig(fps=args.fps, seconds=args.seconds)
                    motions = {spec: load_scene_motion(spec, cfg)}
                make_scene(spec, level, args.seconds, seed, seq, w, h, args.fps, motion=motions[spec],
                           contact_sheet_frames=6)
                status = "written"
            except Exception as exc:  # keep going: report at the end
                failed.append((name, f"{type(exc).__name__}: {exc}"))
                print(f"[{k + 1}/{len(entries)}] {name}: FAILED {exc}", flush=True)
                continue
        meta = yaml.safe_load((seq / "meta.yaml").read_text())
        n = int(meta["num_frames"])
        dt = time.perf_counter() - t0
        print(f"[{k + 1}/{len(entries)}] {name}: {status}, {n} frames, {dt:.1f} s"
              + (f" ({dt / n * 1000:.0f} ms per stereo frame incl. motion)" if status == "written" else ""),
              flush=True)
        index.append(dict(name=name, motion=spec, level=level, seed=seed, frames=n))
    (args.out / "suite.yaml").write_text(yaml.safe_dump(dict(
        size=f"{w}x{h}", fps=args.fps, seconds=args.seconds, levels=levels, sequences=index), sort_keys=False))
    print(f"{args.out}: {len(index)} sequences in {time.perf_counter() - t_all:.0f} s"
          + (f", {len(failed)} failed" if failed else ""))
    for name, why in failed:
        print(f"  {name}: {why}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
