#!/usr/bin/env python
"""Write the standard synthetic benchmark suite in one call.

    python scripts/make_suite.py --out suite              # the packaged CMU clips (or $TORCHMOCAP_MOCAP_DIR)
    python scripts/make_suite.py --mocap-dir /path/to/mocap --out suite --levels clean,hard --seconds 6
    python scripts/make_suite.py --split report --mocap-dir /path/to/mocap --out report --seconds 5

Every ``*.bvh`` in --mocap-dir (default: ``torchmocap.synth.mocap_data.mocap_folder()``) plus
every procedural motion, times every level in --levels, each with a fixed seed derived from its
name (so the suite regenerates identically), each sequence folder with a contact sheet.
SUITE/suite.yaml lists the sequences (name, motion, level, seed, frames). An existing complete
sequence is kept unless --overwrite.

``--split tuning|report`` writes one split of the development suite instead
(``torchmocap.synth.splits``): its clips (``--motions K``: the first K; ``all``: the report split's
reserve too) at the levels clean, cluttered, dense and hard, each sequence randomised from its own
seed (initial facing, start in the clip, the clip's own root travel kept, randomised body, shirt
and background), and each entry of suite.yaml tagged with what makes it hard
(``torchmocap.evaluation.failure_modes.sequence_tags``). Tune on the tuning split; report the other.
"""
from __future__ import annotations

import argparse
import sys
import time
import zlib
from pathlib import Path

import yaml

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from torchmocap.evaluation.failure_modes import sequence_tags  # noqa: E402
from torchmocap.synth.bvh import load_bvh  # noqa: E402
from torchmocap.synth.mocap_data import mocap_folder  # noqa: E402
from torchmocap.synth.splits import SPLIT_LEVELS, SPLITS, plan_sequence, split_motions  # noqa: E402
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


def motions_arg(text: str) -> str:
    """``--motions``: ``all`` or a count of clips >= 1."""
    if text == "all" or (text.isdigit() and int(text) >= 1):
        return text
    raise argparse.ArgumentTypeError(f"expected 'all' or a number of clips >= 1, got {text!r}")


def split_entries(mocap_dir: Path, split: str, levels, motions: str, seconds: float):
    """(name, motion spec, level, seed, scene settings, view) for the split's clips x levels."""
    count = None if motions == "all" else int(motions)
    out = []
    for stem in split_motions(split, count, reserve=motions == "all"):
        path = Path(mocap_dir) / f"{stem}.bvh"
        if not path.is_file():
            raise FileNotFoundError(f"{path}: clip of the {split} split not found (give --mocap-dir)")
        bvh = load_bvh(path)
        clip_s = bvh.n_frames * bvh.frame_time_s
        for level in levels:
            plan = plan_sequence(split, stem, level, clip_s, seconds)
            out.append((plan.name, str(path), level, plan.seed, plan.settings, plan.view))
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
    p.add_argument("--split", choices=SPLITS, default=None,
                   help="write this split of the development suite (levels default clean,cluttered,dense,hard)")
    p.add_argument("--motions", default=None, type=motions_arg,
                   help="--split: the first K clips of the split, or 'all' (default: all clips of the split "
                        "without the report reserve)")
    args = p.parse_args(argv)
    if args.split and args.levels == ",".join(SCENE_LEVELS):
        args.levels = ",".join(SPLIT_LEVELS)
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
    if args.split:
        try:
            entries = split_entries(args.mocap_dir, args.split, levels, args.motions or "999", args.seconds)
        except (FileNotFoundError, ValueError) as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
    else:
        entries = [e + ({}, None) for e in suite_entries(args.mocap_dir, levels, procedural)]
    args.out.mkdir(parents=True, exist_ok=True)
    w, h = args.size
    index, failed = [], []
    t_all = time.perf_counter()
    motions = {}
    for k, (name, spec, level, seed, settings, view) in enumerate(entries):
        seq = args.out / name
        done = (seq / "meta.yaml").is_file() and (seq / "contact_sheet.png").is_file()
        t0 = time.perf_counter()
        if done and not args.overwrite:
            status = "kept"
        else:
            try:
                key = (spec, tuple(sorted(settings.items())))
                if key not in motions:  # one retargeting per motion placement, shared by its levels
                    cfg = SceneConfig(fps=args.fps, seconds=args.seconds, **settings)
                    motions = {key: load_scene_motion(spec, cfg)}
                make_scene(spec, level, args.seconds, seed, seq, w, h, args.fps, motion=motions[key],
                           contact_sheet_frames=6, **settings)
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
        entry = dict(name=name, motion=spec, level=level, seed=seed, frames=n)
        if args.split:
            entry.update(split=args.split, view=view, settings=settings, tags=sequence_tags(seq))
        index.append(entry)
    (args.out / "suite.yaml").write_text(yaml.safe_dump(dict(
        size=f"{w}x{h}", fps=args.fps, seconds=args.seconds, levels=levels, split=args.split,
        sequences=index), sort_keys=False))
    print(f"{args.out}: {len(index)} sequences in {time.perf_counter() - t_all:.0f} s"
          + (f", {len(failed)} failed" if failed else ""))
    for name, why in failed:
        print(f"  {name}: {why}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
