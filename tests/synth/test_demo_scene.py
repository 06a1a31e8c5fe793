"""The demo keeps its scene under OUT (so ``export --truth OUT/demo_scene`` works), scene
progress bars, and the scene scripts on the packaged CMU clips (no other motion folder)."""
import importlib.util
from pathlib import Path

import imageio_ffmpeg
import yaml

from torchmocap import track
from torchmocap.export import main as export_main
from torchmocap.sources import open_sequence
from torchmocap.synth.mocap_data import ENV_VAR, PACKAGED_MOCAP
from torchmocap.synth.scene import make_scene, scene_is_current

SCRIPTS = Path(__file__).resolve().parents[2] / "scripts"


def _script(name):
    spec = importlib.util.spec_from_file_location(name, SCRIPTS / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_demo_keeps_its_scene_under_out_and_export_truth_works(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(track, "DEFAULT_SCENE", dict(motion="procedural:wave", level="clean", seconds=0.2, seed=0))
    out = tmp_path / "out"
    assert track.main(["--out", str(out), "--max-frames", "3", "--particles", "60"]) == 0
    cap = capsys.readouterr()
    scene = out / "demo_scene"
    assert f"rendering the demo scene (procedural:wave, clean, 0 s) into {scene}/" in cap.out
    assert f"python -m torchmocap.export {out} --format plots --truth {scene}" in cap.out
    assert "rendering demo_scene" in cap.err and "6/6" in cap.err  # the render's progress bar
    seq = open_sequence(scene)
    assert seq.num_frames == 6 and seq.truth_joints_mm.shape == (6, 11, 3)
    meta = next(imageio_ffmpeg.read_frames(str(out / "overlay.mp4")))
    assert meta["codec"].startswith("h264")
    # a second demo (the README's first command, run again) replaces its own earlier run without
    # --overwrite and keeps the rendered scene (same settings): no frame is written again
    stamp = (scene / "left" / "000000.png").stat().st_mtime_ns
    assert track.main(["--out", str(out), "--max-frames", "2", "--particles", "60", "--quiet"]) == 0
    cap = capsys.readouterr()
    assert "rendered before" in cap.out and "rendering demo_scene" not in cap.err
    assert (scene / "left" / "000000.png").stat().st_mtime_ns == stamp
    assert sorted({line.split(",")[0] for line in (out / "poses.csv").read_text().splitlines()[1:]}) == ["0", "1"]
    # the walkthrough's truth command on the demo's output
    assert export_main([str(out), "--format", "plots", "--truth", str(scene)]) == 0
    assert sorted(p.name for p in (out / "plots").iterdir()) == ["dofs.png", "skeleton.mp4", "skeleton.png"]
    assert "plots of out" in capsys.readouterr().err  # the plots' progress bar


def test_scene_is_current_tells_settings_and_incomplete_folders(tmp_path):
    seq = make_scene("procedural:turn", "clean", 0.1, 1, tmp_path / "s", 64, 48)
    assert scene_is_current(seq, "procedural:turn", "clean", 0.1, 1, 64, 48)
    assert not scene_is_current(seq, "procedural:turn", "clean", 0.1, 2, 64, 48)  # another seed
    assert not scene_is_current(seq, "procedural:wave", "clean", 0.1, 1, 64, 48)
    assert not scene_is_current(seq, "procedural:turn", "cluttered", 0.1, 1, 64, 48)
    (seq / "right" / "000001.png").unlink()
    assert not scene_is_current(seq, "procedural:turn", "clean", 0.1, 1, 64, 48)
    assert not scene_is_current(tmp_path / "nothing", "procedural:turn", "clean", 0.1, 1, 64, 48)
    calls = []
    make_scene("procedural:turn", "clean", 0.1, 1, tmp_path / "t", 64, 48, progress=lambda i, n: calls.append((i, n)))
    assert calls == [(0, 3), (1, 3), (2, 3)]


def test_make_dataset_takes_a_packaged_clip_name(tmp_path, monkeypatch):
    monkeypatch.delenv(ENV_VAR, raising=False)
    mod = _script("make_dataset")
    assert mod.resolve_motion("cmu_002_03") == str(PACKAGED_MOCAP / "cmu_002_03.bvh")
    assert mod.resolve_motion("procedural:wave") == "procedural:wave"
    assert mod.resolve_motion("some/where/else.bvh") == "some/where/else.bvh"  # a path stays a path
    out = tmp_path / "seq"
    assert mod.main(["--motion", "cmu_002_03", "--seconds", "0.2", "--out", str(out), "--size", "64x48",
                     "--quiet"]) == 0
    meta = yaml.safe_load((out / "meta.yaml").read_text())
    assert meta["source_motion"]["source"] == str(PACKAGED_MOCAP / "cmu_002_03.bvh") and meta["num_frames"] == 6
    assert mod.main(["--motion", "cmu_999_99", "--out", str(tmp_path / "x"), "--quiet"]) == 2


def test_make_suite_builds_from_the_packaged_clips(tmp_path, monkeypatch):
    monkeypatch.delenv(ENV_VAR, raising=False)
    monkeypatch.syspath_prepend(str(SCRIPTS))  # make_suite imports make_dataset
    mod = _script("make_suite")
    entries = mod.suite_entries(mod.mocap_folder(None), ["clean"], procedural=[])
    assert [e[0] for e in entries] == [f"{p.stem}_clean" for p in sorted(PACKAGED_MOCAP.glob("*.bvh"))]
    assert mod.main(["--out", str(tmp_path / "suite"), "--levels", "clean", "--seconds", "0.1", "--size", "64x48",
                     "--procedural", "wave", "--mocap-dir", str(tmp_path / "nope")]) == 2
    # one clip of each skeleton family renders (all eight: scripts/make_suite.py --out suite, ~10 s)
    clips = tmp_path / "clips"
    clips.mkdir()
    for name in ("cmu_002_03", "cmu_131_01_native31", "cmu_61_01_salsa_follow"):
        (clips / f"{name}.bvh").symlink_to(PACKAGED_MOCAP / f"{name}.bvh")
    monkeypatch.setenv(ENV_VAR, str(clips))
    assert mod.main(["--out", str(tmp_path / "suite"), "--levels", "clean", "--seconds", "0.1", "--size", "64x48",
                     "--procedural", "wave"]) == 0
    index = yaml.safe_load((tmp_path / "suite" / "suite.yaml").read_text())["sequences"]
    assert [e["name"] for e in index] == ["cmu_002_03_clean", "cmu_131_01_native31_clean",
                                          "cmu_61_01_salsa_follow_clean", "procedural_wave_clean"]
    assert all(open_sequence(tmp_path / "suite" / e["name"]).num_frames == 3 for e in index)


def test_the_demo_does_not_replace_a_run_of_another_sequence(tmp_path_factory, tmp_path, capsys):
    from conftest import tiny_scene

    out = tmp_path / "out"
    assert track.main([str(tiny_scene(tmp_path_factory, "wave")), "--out", str(out), "--max-frames", "2",
                       "--particles", "60", "--quiet"]) == 0
    before = (out / "summary.json").read_bytes()
    assert track.main(["--out", str(out), "--max-frames", "2", "--particles", "60", "--quiet"]) == 2
    assert "holds another run" in capsys.readouterr().err
    assert (out / "summary.json").read_bytes() == before and not (out / "demo_scene").exists()


def test_make_suite_writes_a_randomised_tagged_split(tmp_path, monkeypatch):
    """--split: the split's clips (here a packaged clip under a report clip's name), each sequence with its drawn
    settings in meta.yaml, a randomised person whose subject.yaml is not the truth, and tags from its truth."""
    monkeypatch.syspath_prepend(str(SCRIPTS))
    mod = _script("make_suite")
    from torchmocap.synth.splits import REPORT_MOTIONS, plan_sequence

    clips = tmp_path / "clips"
    clips.mkdir()
    (clips / f"{REPORT_MOTIONS[0]}.bvh").symlink_to(PACKAGED_MOCAP / "cmu_002_03.bvh")
    out = tmp_path / "report"
    assert mod.main(["--split", "report", "--motions", "1", "--mocap-dir", str(clips), "--out", str(out),
                     "--levels", "clean", "--seconds", "0.3", "--size", "64x48"]) == 0
    suite = yaml.safe_load((out / "suite.yaml").read_text())
    (entry,) = suite["sequences"]
    plan = plan_sequence("report", REPORT_MOTIONS[0], "clean", clip_seconds=86 / 60, seconds=0.3)
    assert suite["split"] == "report" and entry["name"] == plan.name and entry["seed"] == plan.seed
    assert entry["settings"] == plan.settings and entry["view"] == plan.view
    meta = yaml.safe_load((out / plan.name / "meta.yaml").read_text())
    assert meta["scene"]["facing_deg"] == plan.settings["facing_deg"] and meta["scene"]["randomise_body"]
    given = yaml.safe_load((out / plan.name / "subject.yaml").read_text())
    true = meta["body"]["subject_true"]
    errors = [given[k] / true[k] - 1 for k in ("shoulder_width", "torso_length", "upper_arm_length")]
    assert all(abs(e) <= 0.04 + 1e-6 for e in errors) and any(abs(e) > 1e-4 for e in errors)  # lengths +-4 %
    assert entry["tags"]["level"] == "clean" and entry["tags"]["shirt_family"] == plan.settings["shirt_family"]
    assert mod.main(["--split", "report", "--motions", "2", "--mocap-dir", str(clips), "--out", str(out)]) == 2
