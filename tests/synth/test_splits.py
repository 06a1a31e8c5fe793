"""The development suite's tuning and report splits: disjoint motions, seeded plans."""

from __future__ import annotations

import numpy as np
import pytest

from torchmocap.synth.splits import (REPORT_MOTIONS, REPORT_RESERVE, SPLIT_LEVELS, TUNING_MOTIONS, VIEW_ODDS,
                                     plan_sequence, split_motions)


def test_splits_share_no_motion_and_the_report_has_a_new_subject():
    tuning, report = set(TUNING_MOTIONS), set(REPORT_MOTIONS) | set(REPORT_RESERVE)
    assert not tuning & report
    assert len(REPORT_MOTIONS) >= 10 and len(REPORT_MOTIONS) * len(SPLIT_LEVELS) >= 30
    subject = lambda m: m.split("_")[1]  # noqa: E731
    assert {subject(m) for m in report} - {subject(m) for m in tuning}  # subject 003 is the report's only
    assert split_motions("report", 3) == REPORT_MOTIONS[:3]
    assert split_motions("report", reserve=True) == REPORT_MOTIONS + REPORT_RESERVE
    with pytest.raises(ValueError, match="unknown split"):
        split_motions("test")


def test_plans_are_seeded_and_differ_between_splits():
    a = plan_sequence("report", "cmu_003_01", "clean", clip_seconds=20.0)
    assert a == plan_sequence("report", "cmu_003_01", "clean", clip_seconds=20.0)
    assert a.seed != plan_sequence("tuning", "cmu_003_01", "clean", clip_seconds=20.0).seed
    assert a.seed != plan_sequence("report", "cmu_003_01", "hard", clip_seconds=20.0).seed
    assert a.settings["travel"] == "keep"


def test_views_and_starts_follow_their_stated_ranges():
    plans = [plan_sequence("report", f"clip{k}", lv, clip_seconds=8.0, seconds=5.0)
             for k in range(150) for lv in SPLIT_LEVELS]
    views = np.array([p.view for p in plans])
    for view, prob, (lo, hi) in VIEW_ODDS:
        assert np.mean(views == view) == pytest.approx(prob, abs=0.05)
        facing = np.array([abs(p.settings["facing_deg"]) if view == "side" else p.settings["facing_deg"]
                           for p in plans if p.view == view])
        assert facing.min() >= lo - 1e-6 and facing.max() <= hi + 1e-6
    starts = np.array([p.settings["start_s"] for p in plans])
    assert starts.min() >= 0.0 and starts.max() <= 8.0 - 5.0
    short = plan_sequence("report", "clip", "clean", clip_seconds=4.0, seconds=5.0)
    assert short.settings["start_s"] == 0.0
