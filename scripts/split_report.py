#!/usr/bin/env python
"""The development suite's report: an evaluation's results grouped by level and failure mode.

    python scripts/make_suite.py --split report --mocap-dir DIR --out report_suite --seconds 5
    python -m torchmocap.evaluate report_suite --out report_eval --runs 1
    python scripts/split_report.py report_eval [--out report_eval/modes.md]

Reads EVAL/results.json (``python -m torchmocap.evaluate``), averages each sequence's runs, takes
each sequence's tags from its suite's suite.yaml (``make_suite.py --split`` writes them) or
measures them from its truth (``torchmocap.evaluation.failure_modes.sequence_tags``), and
writes the tables per acceptance group (clean + cluttered, dense + hard), per level and per
failure mode (walking, turning/back, out of frame, dense clutter, dark shirt), with each
sequence's row below them.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import yaml

from torchmocap.evaluation.failure_modes import format_mode_tables, mode_tables, sequence_tags

KEYS = ("mpjpe_mm", "frames_to_init", "lost_frames_after_init", "frames", "frames_with_estimate")


def per_sequence_means(results: dict) -> tuple[dict[str, dict], dict[str, str]]:
    """Sequence name -> the mean over its runs of KEYS; sequence name -> its folder."""
    runs: dict[str, list[dict]] = {}
    paths = {}
    for r in results["runs"]:
        runs.setdefault(r["sequence"], []).append(r["metrics"] | {"frames": r["frames"]})
        paths[r["sequence"]] = r["path"]
    out = {}
    for name, ms in runs.items():
        out[name] = {k: float(np.mean([np.nan if m.get(k) is None else float(m[k]) for m in ms])) for k in KEYS}
    return out, paths


def suite_tags(paths: dict[str, str]) -> dict[str, dict]:
    """Each sequence's tags: from its suite.yaml entry when it has them, else measured."""
    tags = {}
    index = {}
    for suite in {Path(p).parent for p in paths.values()}:
        f = suite / "suite.yaml"
        if f.is_file():
            for e in (yaml.safe_load(f.read_text()) or {}).get("sequences", []):
                if "tags" in e:
                    index[str(suite / e["name"])] = e["tags"]
    for name, p in paths.items():
        tags[name] = index.get(str(Path(p))) or sequence_tags(p)
    return tags


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("evaluation", type=Path, help="an evaluation's output folder (with results.json)")
    p.add_argument("--out", type=Path, default=None, help="markdown file (default EVAL/modes.md)")
    args = p.parse_args(argv)
    res_file = args.evaluation / "results.json"
    if not res_file.is_file():
        print(f"error: {res_file}: no such file (run python -m torchmocap.evaluate first)", file=sys.stderr)
        return 2
    results = json.loads(res_file.read_text())
    means, paths = per_sequence_means(results)
    tags = suite_tags(paths)
    tables = mode_tables(means, tags)
    lines = [format_mode_tables(tables), "| sequence | level | modes | MPJPE mm | init frame | lost frames |",
             "|---|---|---|---:|---:|---:|"]
    for name in sorted(means, key=lambda n: (tags[n]["level"], n)):
        m, t = means[name], tags[name]
        lines.append(f"| {name} | {t['level']} | {', '.join(t['modes']) or '-'} | {m['mpjpe_mm']:.1f} | "
                     f"{m['frames_to_init']:.0f} | {m['lost_frames_after_init']:.0f} |")
    text = "\n".join(lines) + "\n"
    out = args.out or args.evaluation / "modes.md"
    out.write_text(text)
    print(text)
    print(f"written {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
