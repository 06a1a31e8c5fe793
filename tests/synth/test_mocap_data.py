"""The packaged CMU clips and the folder finder (torchmocap.synth.mocap_data)."""
import ast
import fnmatch
import re
import sys
from pathlib import Path

import bvhio
import numpy as np
import pytest

from conftest import REPO, mocap_dir
from torchmocap.synth.bvh import load_bvh
from torchmocap.synth.mocap_data import ENV_VAR, PACKAGED_MOCAP, find_clip, list_clips, mocap_folder
from torchmocap.synth.motion import map_bvh

sys.path.insert(0, str(REPO / "scripts"))
from trim_bvh import trim_bvh_text  # noqa: E402

PACKAGED = ("cmu_002_03", "cmu_002_05", "cmu_005_02", "cmu_005_12", "cmu_006_02", "cmu_007_01",
            "cmu_131_01_native31", "cmu_61_01_salsa_follow")


def test_packaged_clips_are_valid_bvh_read_by_bvhio():
    clips = sorted(PACKAGED_MOCAP.glob("*.bvh"))
    assert [p.stem for p in clips] == sorted(PACKAGED)
    assert sum(p.stat().st_size for p in clips) < 6e6  # a few MB in all
    for p in clips:
        ours = load_bvh(p)
        ref = bvhio.readAsBvh(str(p))  # an independent reader
        assert ref.FrameCount == ours.n_frames, p.name
        assert ref.FrameTime == pytest.approx(ours.frame_time_s), p.name
        names = [n for n, end in zip(ours.joint_names, ours.is_end_site) if not end]
        assert [j.Name for j, _, _ in ref.Root.layout()] == names, p.name
        # the motion lines as plain numbers (numpy's parser) equal our parser's frames
        text = p.read_text()
        rows = np.loadtxt(text[text.index("Frame Time:"):].splitlines()[1:], ndmin=2)
        np.testing.assert_array_equal(rows, ours.frames)
        assert ours.n_frames <= np.ceil(5.0 / ours.frame_time_s) + 3, p.name  # 4-5 s (+ a lead-in)


def test_licence_notice_beside_the_clips():
    text = (PACKAGED_MOCAP / "README.md").read_text()
    assert "mocap.cs.cmu.edu" in text and "NSF EIA-0196217" in text and "may not resell this data" in text
    for name in PACKAGED:
        assert f"{name}.bvh" in text


def test_package_data_lists_every_packaged_file():
    text = (REPO / "pyproject.toml").read_text()
    section = text[text.index("[tool.setuptools.package-data]"):]
    patterns = ast.literal_eval(re.search(r'^"torchmocap\.synth"\s*=\s*(\[.*?\])', section, re.M).group(1))
    root = REPO / "torchmocap" / "synth"
    for f in (root / "data").rglob("*"):
        if f.is_file():
            rel = f.relative_to(root).as_posix()
            assert any(fnmatch.fnmatch(rel, pat) for pat in patterns), rel


def test_every_packaged_clip_maps_onto_the_key_points():
    families = {map_bvh(load_bvh(p)).family for p in list_clips(PACKAGED_MOCAP)}
    assert families == {"iclone_cc", "daz", "cmu31_native"}


def test_trimmed_clips_are_the_originals_first_frames():
    """Where the full folder is at hand, every packaged clip is the original cut by
    scripts/trim_bvh.py; without it, the trimming is checked on a packaged clip cut again."""
    full = mocap_dir()
    for name in PACKAGED:
        packed = (PACKAGED_MOCAP / f"{name}.bvh").read_bytes()
        src = full / f"{name}.bvh"
        original = src.read_bytes() if src.is_file() and full != PACKAGED_MOCAP else packed
        head, _, rest = packed.partition(b"MOTION")
        assert original.startswith(head + b"MOTION"), name  # the hierarchy byte for byte
        motion = lambda b: [ln for ln in b.partition(b"MOTION")[2].splitlines()[3:] if ln.strip()]  # noqa: E731
        kept = motion(packed)
        assert motion(original)[:len(kept)] == kept, name
    text = (PACKAGED_MOCAP / "cmu_002_05.bvh").read_text()
    cut = trim_bvh_text(text, 1.0, extra_frames=2)
    m, ref = load_bvh_text(cut), load_bvh(PACKAGED_MOCAP / "cmu_002_05.bvh")
    assert m.n_frames == 62 and "Frames: 62\n" in cut
    np.testing.assert_array_equal(m.frames, ref.frames[:62])
    assert cut.partition("MOTION")[0] == text.partition("MOTION")[0]


def load_bvh_text(text):
    from torchmocap.synth.bvh import parse_bvh

    return parse_bvh(text, source="cut.bvh")


def test_mocap_folder_order_argument_environment_packaged(tmp_path, monkeypatch):
    (tmp_path / "a").mkdir()
    (tmp_path / "a" / "x.bvh").write_text("HIERARCHY\n")
    (tmp_path / "b").mkdir()
    (tmp_path / "b" / "y.bvh").write_text("HIERARCHY\n")
    monkeypatch.delenv(ENV_VAR, raising=False)
    assert mocap_folder() == PACKAGED_MOCAP
    monkeypatch.setenv(ENV_VAR, str(tmp_path / "b"))
    assert mocap_folder() == tmp_path / "b"
    assert mocap_folder(tmp_path / "a") == tmp_path / "a"
    assert find_clip("y") == tmp_path / "b" / "y.bvh" == find_clip("y.bvh")
    monkeypatch.setenv(ENV_VAR, "")
    assert mocap_folder() == PACKAGED_MOCAP
    assert find_clip("cmu_002_05") == PACKAGED_MOCAP / "cmu_002_05.bvh"


def test_mocap_folder_errors_name_the_folder(tmp_path, monkeypatch):
    monkeypatch.setenv(ENV_VAR, str(tmp_path / "missing"))
    with pytest.raises(FileNotFoundError, match=r"missing: no such folder \(\$TORCHMOCAP_MOCAP_DIR\)"):
        mocap_folder()
    with pytest.raises(FileNotFoundError, match=r"empty: no such folder \(the folder given\)"):
        mocap_folder(tmp_path / "empty")
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileNotFoundError, match="empty: no .bvh files"):
        mocap_folder(tmp_path / "empty")
    with pytest.raises(FileNotFoundError, match=r"no clip 'cmu_999_01'.*clips there: cmu_002_03, cmu_002_05"):
        find_clip("cmu_999_01", PACKAGED_MOCAP)
    assert Path(PACKAGED_MOCAP).is_dir()
