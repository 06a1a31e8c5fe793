"""How well the shirt region measures the torso's depth (``blobs.shirt_depth``), per level of a suite.

    python scripts/torso_depth_study.py SUITE --out OUT [--levels clean,cluttered,dense,hard]
        [--windows 0,1.5] [--sequences A,B]

For every frame of every sequence with ground truth: the shirt masks of the tracker's image
line (the colours learned as ``python -m torchmocap.track`` learns them, default
configuration), the lower-torso band measured with each ``--windows`` value of
``mode_window_px`` (0: every row's midpoint, interquartile mean; > 0: the rows whose two ends
agree, ``modal_ends``), against the true pose's torso point (the model torso's axis at the
band's mid-height, ``LikelihoodFactory.torso_depth_from_links`` of ``truth/poses.csv``).
No filter runs: the measurement depends on the masks alone. The frames compared are those
every window measures. Errors in pixels of disparity
(mm / (z^2 / f B)). Writes ``OUT/torso_depth.md`` and ``.json``: per level the frames
measured, the median and 90th percentile |error| and the share over 1 px, per window; and
each sequence's median.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch
import yaml

from torchmocap.blobs.shirt_depth import measure_shirt_depth
from torchmocap.config import TrackConfig, replace_path
from torchmocap.sources import open_sequence
from torchmocap.tracking import Tracker
from torchmocap.evaluation.jobs import RUN_FAILURES


def sequence_errors(seq_dir: Path, windows: list[float]) -> dict[float, np.ndarray]:
    """Per window, ``[frames]`` the signed error of the measured depth in px of disparity, on the
    frames every window measures (and the truth has)."""
    seq = open_sequence(seq_dir)
    try:
        tracker = Tracker(replace_path(TrackConfig(), "compute.device", "cpu"), seq.rig, seq.subject, fps=seq.fps)
        truth_q = torch.as_tensor(np.asarray(seq.truth_poses[1]), dtype=torch.float32)
        with torch.no_grad():
            truth_z = tracker.likelihood.torso_depth_from_links(tracker.model(torch.nan_to_num(truth_q)).link_poses)
        truth_z = torch.where(torch.isfinite(truth_q).all(-1), truth_z, float("nan")).numpy()
        band = tracker.config.cues.torso_band_mm
        errors: dict[float, list[float]] = {w: [] for w in windows}
        for frame in seq.frames(0, seq.num_frames):
            if frame.missing or not np.isfinite(truth_z[frame.index]) or \
                    not tracker.learn_colors_once(frame.left, frame.right):
                continue
            maps = tracker.image_maps(np.stack((frame.left, frame.right)))
            found = {w: measure_shirt_depth(maps.shirt, tracker.rig, band, host_rig=tracker.blob_search.detector.rig,
                                            mode_window_px=w) for w in windows}
            if all(m is not None for m in found.values()):  # the same frames for every window
                for w, m in found.items():
                    errors[w].append((m.depth_mm - truth_z[frame.index]) / m.mm_per_px)
    finally:
        seq.close()
    return {w: np.asarray(e) for w, e in errors.items()}


def summary(err: np.ndarray) -> dict:
    a = np.abs(err)
    return {"frames": int(len(a)), "median_px": float(np.median(a)) if len(a) else float("nan"),
            "p90_px": float(np.percentile(a, 90)) if len(a) else float("nan"),
            "over_1px": float((a > 1.0).mean()) if len(a) else float("nan")}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("suite", type=Path)
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--levels", default="clean,cluttered,dense,hard")
    ap.add_argument("--windows", default="0,1.5", help="mode_window_px values, comma-separated")
    ap.add_argument("--sequences", default=None, help="only these comma-separated sequence names")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    windows = [float(w) for w in args.windows.split(",")]
    index = yaml.safe_load((args.suite / "suite.yaml").read_text())["sequences"]
    entries = [e for e in index if e["level"] in args.levels.split(",")
               and (args.sequences is None or e["name"] in args.sequences.split(","))]
    per_seq, per_level = {}, {}
    for e in entries:
        try:
            err = sequence_errors(args.suite / e["name"], windows)
        except RUN_FAILURES as exc:  # as evaluate: no colour shows a person, cameras swapped; left out, said so
            print(f"{e['name']}: left out ({exc})".split(";")[0], flush=True)
            continue
        per_seq[e["name"]] = {str(w): summary(v) for w, v in err.items()}
        for w, v in err.items():
            per_level.setdefault(e["level"], {}).setdefault(w, []).append(v)
        print(e["name"], {w: round(s["median_px"], 2) for w, s in per_seq[e["name"]].items()}, flush=True)
    head = " | ".join(f"window {w:g}: frames / median / p90 px / over 1 px" for w in windows)
    rows = [f"| level | {head} |", "|---|" + "---:|" * len(windows)]
    levels = {}
    for level, by_w in per_level.items():
        levels[level] = {str(w): summary(np.concatenate(v)) for w, v in by_w.items()}
        rows.append(f"| {level} | " + " | ".join(
            f"{s['frames']} / {s['median_px']:.2f} / {s['p90_px']:.2f} / {100 * s['over_1px']:.0f} %"
            for s in levels[level].values()) + " |")
    rows += ["", "| sequence | " + " | ".join(f"median px, window {w:g}" for w in windows) + " |",
             "|---|" + "---:|" * len(windows)]
    for name, by_w in per_seq.items():
        rows.append(f"| {name} | " + " | ".join(f"{s['median_px']:.2f}" for s in by_w.values()) + " |")
    text = "\n".join(rows) + "\n\n|error|: measured minus the true pose's torso point depth, in px of disparity.\n"
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "torso_depth.md").write_text(text)
    (args.out / "torso_depth.json").write_text(json.dumps({"levels": levels, "sequences": per_seq}, indent=1))
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
