"""Failure-mode tags measured from a sequence's truth, and the tables grouped by them."""

from __future__ import annotations

import csv
import math
import shutil

import numpy as np
import pytest

from conftest import tiny_scene
from torchmocap.evaluation.failure_modes import (failure_modes, format_mode_tables, mode_tables, sequence_tags,
                                                 shoulder_yaw_deg)


def test_shoulder_yaw_front_side_back():
    w = 180.0
    right = np.zeros((4, 3))
    left = np.array([[w, 0, 0], [0, 0, w], [-w, 0, 0], [0, 0, -w]])  # front, turned left, back, turned right
    yaw = shoulder_yaw_deg(left, right)
    assert yaw[0] == pytest.approx(0.0)
    assert abs(yaw[1]) == pytest.approx(90.0)
    assert abs(yaw[2]) == pytest.approx(180.0)
    assert yaw[1] == pytest.approx(-yaw[3])


def _rewrite_truth(folder, edit):
    """Apply ``edit(frame, joint, xyz) -> xyz`` to every row of truth/joints.csv."""
    path = folder / "truth" / "joints.csv"
    rows = list(csv.reader(path.open()))
    out = [rows[0]]
    for fr, joint, *xyz in rows[1:]:
        out.append([fr, joint, *map(str, edit(int(fr), joint, np.array(list(map(float, xyz)))))])
    with path.open("w", newline="") as fh:
        csv.writer(fh, lineterminator="\n").writerows(out)


def test_tags_measure_travel_and_out_of_frame(tmp_path_factory, tmp_path):
    seq = tmp_path / "seq"
    shutil.copytree(tiny_scene(tmp_path_factory, "wave"), seq)
    base = sequence_tags(seq)
    assert base["travel_mm"] < 200 and base["out_of_frame_fraction"] == 0.0 and "walking" not in base["modes"]
    n = len({r[0] for r in list(csv.reader((seq / "truth" / "joints.csv").open()))[1:]})
    away = 1000.0  # the whole body walks 1 m away over the clip, and the head leaves the image in the last 5 frames

    def edit(fr, joint, xyz):
        xyz = xyz + np.array([0.0, 0.0, away * fr / (n - 1)])
        if joint == "head" and fr >= n - 5:
            xyz[0] += 5000.0
        return xyz

    _rewrite_truth(seq, edit)
    tags = sequence_tags(seq)
    pelvis = np.array([[float(v) for v in r[2:]] for r in csv.reader((seq / "truth" / "joints.csv").open())
                       if r[1] == "pelvis"])
    assert tags["travel_mm"] == pytest.approx(np.linalg.norm(pelvis - pelvis[0], axis=1).max(), abs=0.1)
    assert tags["depth_range_mm"] == pytest.approx(np.ptp(pelvis[:, 2]), abs=0.1)
    assert tags["out_of_frame_fraction"] == pytest.approx(5 / n, abs=1e-3)
    assert "walking" in tags["modes"] and "out of frame" in tags["modes"]


def test_modes_from_tags():
    tags = dict(level="dense", shirt_rgb=[20, 25, 60], travel_mm=100.0, side_fraction=0.2, back_fraction=0.1,
                out_of_frame_fraction=0.0)
    assert failure_modes(tags) == ["turning/back", "dense clutter", "dark shirt"]
    tags.update(level="clean", shirt_rgb=[30, 70, 200], side_fraction=0.1, back_fraction=0.1)
    assert failure_modes(tags) == []


def test_mode_tables_group_medians():
    def m(mp, init=0, lost=0, frames=100, est=100):
        return dict(mpjpe_mm=mp, frames_to_init=init, lost_frames_after_init=lost, frames=frames,
                    frames_with_estimate=est)

    per = {"a": m(40.0), "b": m(60.0, init=20, est=80), "c": m(300.0, init=100, est=0), "d": m(math.nan, init=100, est=0)}
    tags = {"a": dict(level="clean", modes=[]), "b": dict(level="cluttered", modes=["walking"]),
            "c": dict(level="dense", modes=["walking", "dense clutter"]), "d": dict(level="hard", modes=[])}
    t = mode_tables(per, tags)
    groups = {r["group"]: r for r in t["groups"]}
    assert groups["clean + cluttered"]["median_mpjpe_mm"] == pytest.approx(50.0)
    assert groups["clean + cluttered"]["over_250mm"] == 0
    assert groups["dense + hard"]["over_250mm"] == 2  # one over 250 mm, one without any estimate
    assert groups["dense + hard"]["initialised"] == 0
    assert groups["all"]["estimate_fraction"] == pytest.approx(180 / 400)
    modes = {r["group"]: r for r in t["modes"]}
    assert modes["walking"]["sequences"] == 2 and modes["walking"]["worst_mpjpe_mm"] == pytest.approx(300.0)
    assert modes["none"]["sequences"] == 2
    text = format_mode_tables(t)
    assert "| clean + cluttered | 2 | 50.0 |" in text
