"""OUT safety: a used OUT is refused unless --overwrite (which removes the old run's files and
only those), an OUT inside SEQ or that is a file is refused; the run manifest of summary.json
(hashes checked with hashlib, the subject with load_subject)."""

import csv
import hashlib
import json
from pathlib import Path

import pytest

from conftest import tiny_scene
from torchmocap.body import load_subject
from torchmocap.outputs.run_folder import OutputFolderError, owned_files, prepare_output_folder
from torchmocap.track import main as track_main

FAST = ["--particles", "150", "--quiet"]


def _touch(path, text="x"):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


def test_refuses_a_file_an_input_folder_and_a_folder_inside_it(tmp_path):
    seq = tmp_path / "seq"
    _touch(seq / "truth" / "joints.csv", "frame,joint,x_mm,y_mm,z_mm\n")
    for out, words in ((_touch(tmp_path / "afile"), "is a file"), (seq, "is the input folder"),
                       (seq / "truth", "is inside the input folder"), (seq / "new" / "deeper", "inside")):
        with pytest.raises(OutputFolderError, match=words):
            prepare_output_folder(out, [seq], overwrite=True)
    assert (seq / "truth" / "joints.csv").read_text() == "frame,joint,x_mm,y_mm,z_mm\n"
    assert not (seq / "new").exists()


def test_overwrite_removes_the_run_files_only(tmp_path):
    out = tmp_path / "out"
    run = [_touch(out / n) for n in ("poses.csv", "joints.csv", "summary.json", "config.yaml", "subject.yaml",
                                     "overlay.mp4", "motion.bvh", "joints.trc", "joints.c3d")]
    run += [_touch(out / "maps" / "000010_gradient.png"), _touch(out / "plots" / "dofs.png")]
    mine = [_touch(out / "notes.txt"), _touch(out / "maps" / "mine.png"), _touch(out / "demo_scene" / "calib.yaml")]
    with pytest.raises(OutputFolderError, match="--overwrite"):
        prepare_output_folder(out)
    assert all(p.exists() for p in run + mine)  # refused: nothing touched
    removed = prepare_output_folder(out, overwrite=True)
    assert sorted(removed) == sorted(run)
    assert not any(p.exists() for p in run) and all(p.exists() for p in mine)
    assert not (out / "plots").exists() and (out / "maps").is_dir()  # emptied folder gone, a user's file kept
    assert prepare_output_folder(out) == []  # nothing of a run left: accepted


def test_an_evaluation_folder(tmp_path):
    out = tmp_path / "eval"
    files = [_touch(out / "results.json"), _touch(out / "error_over_time_a.png"),
             _touch(out / "runs" / "a" / "run0" / "poses.csv"), _touch(out / "runs" / "a" / "run1" / "maps" /
                                                                        "000000_skin.png")]
    other = _touch(out / "runs" / "a" / "README")
    assert sorted(owned_files(out, "evaluation")) == sorted(files)
    with pytest.raises(OutputFolderError, match="another evaluation"):
        prepare_output_folder(out, kind="evaluation")
    prepare_output_folder(out, overwrite=True, kind="evaluation")
    assert not any(p.exists() for p in files) and other.exists() and not (out / "runs" / "a" / "run0").exists()


def _rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_cli_reuse_overwrite_and_out_inside_seq(tmp_path_factory, tmp_path, capsys):
    seq = tiny_scene(tmp_path_factory, "wave")
    out = tmp_path / "run"
    assert track_main([str(seq), "--out", str(out), "--max-frames", "3", *FAST]) == 0
    first = (out / "summary.json").read_bytes()
    capsys.readouterr()

    assert track_main([str(seq), "--out", str(out), "--max-frames", "2", *FAST]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: --out") and "--overwrite" in err[0]
    assert (out / "summary.json").read_bytes() == first and len(_rows(out / "poses.csv")) == 3

    stale = [_touch(out / "overlay.mp4"), _touch(out / "maps" / "000000_shirt.png"), _touch(out / "motion.bvh")]
    user = _touch(out / "my_notes.txt")
    assert track_main([str(seq), "--out", str(out), "--max-frames", "2", "--overwrite", *FAST]) == 0
    printed = capsys.readouterr().out
    assert "removed" in printed and "overlay.mp4" in printed
    assert not any(p.exists() for p in stale) and user.exists() and not (out / "maps").exists()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["finished"] is True and summary["interrupted"] is False
    assert summary["frames"] == summary["frames_done"] == summary["frames_planned"] == 2
    assert len(_rows(out / "poses.csv")) == 2 and len({r["frame"] for r in _rows(out / "joints.csv")}) == 2
    assert (out / "config.yaml").is_file()

    truth = seq / "truth" / "joints.csv"
    before = truth.read_bytes()
    for bad in (seq / "truth", seq):
        assert track_main([str(seq), "--out", str(bad), "--max-frames", "1", "--overwrite", *FAST]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "input folder" in err[0]
    assert truth.read_bytes() == before


def test_manifest_hashes_and_subject(tmp_path_factory, tmp_path, capsys):
    seq = tiny_scene(tmp_path_factory, "wave")
    out = tmp_path / "run"
    config = tmp_path / "preset.yaml"
    config.write_text("filter:\n  particles: 120\n")
    argv = [str(seq), "--out", str(out), "--max-frames", "1", "--quiet", "--config", str(config)]
    assert track_main(argv) == 0
    s = json.loads((out / "summary.json").read_text())
    sha = lambda p: hashlib.sha256(p.read_bytes()).hexdigest()  # noqa: E731
    for name in ("calib.yaml", "subject.yaml", "meta.yaml"):
        assert s["inputs"][name]["sha256"] == sha(seq / name)
    assert s["inputs"]["config_file"]["sha256"] == sha(config)
    assert s["config_sha256"] == sha(out / "config.yaml")
    left = sorted((seq / "left").iterdir())
    fp = s["inputs"]["frames"]["left"]
    assert fp["count"] == len(left) and fp["first"] == left[0].name and fp["last"] == left[-1].name
    assert fp["last_sha256"] == sha(left[-1])
    assert s["command"] == ["python", "-m", "torchmocap.track", *argv] and s["particles"] == 120
    assert s["started_utc"] <= s["ended_utc"] and s["versions"]["torchmocap"]
    assert load_subject(out / "subject.yaml") == load_subject(seq / "subject.yaml")


def test_export_never_replaces_the_run_or_writes_into_the_sequence(tmp_path, capsys):
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from test_export import make_run

    from torchmocap.export import main as export_main

    make_run(tmp_path / "run")
    before = (tmp_path / "run" / "joints.csv").read_bytes()
    for name in ("joints.csv", "poses.csv", "summary.json", "config.yaml", "subject.yaml"):
        assert export_main([str(tmp_path / "run"), "--format", "csv", "--output", str(tmp_path / "run" / name)]) == 2
        assert "is the run's own" in capsys.readouterr().err
    assert (tmp_path / "run" / "joints.csv").read_bytes() == before
    seq = tmp_path / "seq"  # the run's sequence, as its summary.json names it
    (seq / "truth").mkdir(parents=True)
    (tmp_path / "run" / "summary.json").write_text(json.dumps({"sequence": str(seq)}))
    assert export_main([str(tmp_path / "run"), "--format", "trc", "--output", str(seq / "truth" / "poses.csv")]) == 2
    assert "is inside the sequence folder" in capsys.readouterr().err
    assert not (seq / "truth" / "poses.csv").exists()
    assert export_main([str(tmp_path / "run"), "--format", "trc", "--output", str(tmp_path / "j.trc")]) == 0


def test_overwrite_also_removes_the_refined_run_inside(tmp_path):
    from torchmocap.outputs.run_folder import prepare_output_folder

    out = tmp_path / "out"
    for folder in (out, out / "refined"):
        folder.mkdir(parents=True, exist_ok=True)
        for name in ("poses.csv", "joints.csv", "summary.json"):
            (folder / name).write_text("x")
    (out / "refined" / "notes.txt").write_text("mine")
    removed = prepare_output_folder(out, overwrite=True, log=lambda _: None)
    assert {p.relative_to(out).as_posix() for p in removed} >= {"refined/poses.csv", "refined/summary.json"}
    assert sorted(p.name for p in (out / "refined").iterdir()) == ["notes.txt"]  # a user's file stays
