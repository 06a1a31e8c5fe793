"""``python -m torchmocap.calibrate`` on real chessboard photos (Pose2Sim's demo, two cameras
photographed at different times: tests/data/chessboard/pose2sim_demo/README.md) and on rendered
pairs of a known rig; every error path is one ``error:`` line and exit status 2."""
import contextlib
import io
import runpy
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from torchmocap.calibrate import main
from torchmocap.calibration import main as old_main
from torchmocap.geometry import load_calib
from torchmocap.geometry.intrinsics_io import Intrinsics, load_intrinsics, save_intrinsics
from torchmocap.synth.chessboard import Board, write_board_pairs
from torchmocap.synth.scene import SceneConfig, make_rig

DATA = Path(__file__).parent / "data" / "chessboard" / "pose2sim_demo"
BOARD = ["--pattern", "4x7", "--square-mm", "60"]


def plain_opencv(folder: Path):
    """OpenCV's tutorial recipe, independent of torchmocap: findChessboardCorners with its
    default flags, cornerSubPix (11 x 11), calibrateCamera with its default model."""
    names, pts = [], []
    for p in sorted(folder.glob("*.jpg")):
        grey = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
        found, corners = cv2.findChessboardCorners(grey, (4, 7))
        if found:
            crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-4)
            pts.append(cv2.cornerSubPix(grey, corners, (11, 11), (-1, -1), crit))
            names.append(p.name)
    obj = np.zeros((28, 3), np.float32)
    obj[:, :2] = np.mgrid[0:4, 0:7].T.reshape(-1, 2) * 60.0
    rms, K, D, _, _ = cv2.calibrateCamera([obj] * len(pts), pts, grey.shape[::-1], None, None)
    return names, rms, K, D


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def assert_one_error(code, err, *needles):
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    for needle in needles:
        assert needle in lines[0], lines[0]


@pytest.fixture(scope="module")
def intrinsics_runs(tmp_path_factory):
    """``calibrate intrinsics`` of each camera: (exit status, printed text, file, corners sheet)."""
    out = tmp_path_factory.mktemp("intrinsics")
    runs = {}
    for cam in ("cam01", "cam02"):
        text = io.StringIO()
        with contextlib.redirect_stdout(text):
            code = main(["intrinsics", str(DATA / cam), *BOARD, "--out", str(out / f"{cam}.yaml"),
                         "--corners", str(out / f"{cam}.png")])
        runs[cam] = (code, text.getvalue(), out / f"{cam}.yaml", out / f"{cam}.png")
    return runs


@pytest.fixture(scope="module")
def intrinsics_files(intrinsics_runs):
    return {cam: run[2] for cam, run in intrinsics_runs.items()}


@pytest.mark.parametrize("cam", ["cam01", "cam02"])
def test_intrinsics_match_plain_opencv(cam, intrinsics_runs):
    code, out, path, sheet = intrinsics_runs[cam]
    assert code == 0
    names, rms, K, D = plain_opencv(DATA / cam)
    assert len(names) == 6  # 6 of the 7 photos show the whole board
    table = [line.split()[0] for line in out.splitlines() if line.startswith(cam)]
    assert table == names  # the same boards, one table row each
    intr = load_intrinsics(path)
    assert (intr.width, intr.height) == (653, 1152) and intr.views == 6
    for got, want in ((intr.K[0, 0], K[0, 0]), (intr.K[1, 1], K[1, 1]), (intr.K[0, 2], K[0, 2]),
                      (intr.K[1, 2], K[1, 2])):
        assert abs(got / want - 1) < 1e-3
    assert intr.dist.shape == (5,) and intr.dist[4] != 0.0  # OpenCV's default model: k3 free ...
    assert np.allclose(intr.dist, D.ravel(), rtol=1e-2, atol=1e-4)  # ... the same coefficients
    assert abs(intr.rms_px - rms) < 0.01
    pic = cv2.imread(str(sheet))
    assert pic.shape[1] == 4 * 480 + 5 * 6 and pic.shape[0] > 2 * 480  # 7 tiles, 480 px wide each


def test_fix_k3_and_the_file_round_trip(tmp_path, capsys):
    path = tmp_path / "k3.yaml"
    code, _, _ = run(capsys, "intrinsics", f"{DATA}/cam01/*.jpg", *BOARD, "--fix-k3", "--out", path)
    assert code == 0
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)  # a plain OpenCV FileStorage file
    D = fs.getNode("dist_coeffs").mat()
    assert D.shape == (1, 5) and D[0, 4] == 0.0
    assert fs.getNode("pattern").string() == "4x7" and fs.getNode("square_mm").real() == 60.0
    intr = Intrinsics(np.array([[500.0, 0, 160], [0, 501, 120], [0, 0, 1]]), np.array([0.1, -0.2, 0, 0, 0.05]),
                      320, 240, 0.25, 9)
    save_intrinsics(intr, tmp_path / "rt.yaml")
    back = load_intrinsics(tmp_path / "rt.yaml")
    assert np.array_equal(back.K, intr.K) and np.array_equal(back.dist, intr.dist)
    assert (back.width, back.height, back.rms_px, back.views) == (320, 240, 0.25, 9)


def test_unsynchronised_pairs_are_an_error_unless_forced(intrinsics_files, tmp_path, capsys):
    out = tmp_path / "calib.yaml"
    code, _, err = run(capsys, "stereo", DATA / "cam01", DATA / "cam02", *BOARD, "--out", out)
    assert_one_error(code, err, "not synchronised", "--force")
    assert not out.exists()
    held = ["--left-intrinsics", intrinsics_files["cam01"], "--right-intrinsics", intrinsics_files["cam02"]]
    code, _, err = run(capsys, "stereo", DATA / "cam01", DATA / "cam02", *BOARD, *held, "--out", out)
    assert_one_error(code, err, "not synchronised")
    code, text, err = run(capsys, "stereo", DATA / "cam01", DATA / "cam02", *BOARD, "--force", "--out", out)
    assert code == 0 and out.is_file()
    assert err.startswith("warning: ") and "not synchronised" in err
    assert "rejected cam01_02.jpg + cam02_02.jpg: board (4x7 inner corners) not found in the left image" in text
    assert len([line for line in text.splitlines() if line.startswith("cam01_0")]) == 5  # 5 pairs in the table
    # forced: the cameras' own intrinsics are kept (a joint refinement would bend them to absorb the motion)
    fs = cv2.FileStorage(str(out), cv2.FILE_STORAGE_READ)
    assert abs(fs.getNode("K1").mat()[0, 0] / load_intrinsics(intrinsics_files["cam01"]).K[0, 0] - 1) < 1e-9


def test_the_same_images_twice_is_a_zero_baseline(tmp_path, capsys):
    code, _, err = run(capsys, "stereo", DATA / "cam01", DATA / "cam01", *BOARD, "--out", tmp_path / "c.yaml")
    assert_one_error(code, err, "baseline", "the same images for both cameras?")


def test_real_photos_as_a_synchronised_pair_give_the_baseline(intrinsics_files, tmp_path, capsys):
    """A synchronised pair made from real photos: each undistorted cam01 photo is the left image,
    and the right image is that photo seen by a camera at X_right = R X_left + T (T = -110, 2, -5
    mm, toed in 8 degrees). A board on the plane n.X = d (left frame, from solvePnP) maps to the
    right camera by X_right = (R + T n^T / d) X_left, so the right image is the left one warped
    by the plane's homography H = K (R + T n^T / d) K^-1 (same K, no distortion)."""
    intr = load_intrinsics(intrinsics_files["cam01"])
    K = intr.K
    R_true = cv2.Rodrigues(np.array([0.0, np.radians(8.0), 0.0]))[0]
    T_true = np.array([-110.0, 2.0, -5.0])
    obj = np.zeros((28, 3))
    obj[:, :2] = np.mgrid[0:4, 0:7].T.reshape(-1, 2) * 60.0
    for side in ("left", "right"):
        (tmp_path / side).mkdir()
    for p in sorted((DATA / "cam01").glob("*.jpg")):
        left = cv2.undistort(cv2.imread(str(p), cv2.IMREAD_GRAYSCALE), K, intr.dist)
        found, corners = cv2.findChessboardCorners(left, (4, 7))
        if not found:
            continue
        crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-4)
        corners = cv2.cornerSubPix(left, corners, (11, 11), (-1, -1), crit)
        _, rvec, tvec = cv2.solvePnP(obj, corners, K, None)
        n = cv2.Rodrigues(rvec)[0][:, 2]
        H = K @ (R_true + np.outer(T_true, n) / float(n @ tvec.ravel())) @ np.linalg.inv(K)
        cv2.imwrite(str(tmp_path / "left" / f"{p.stem}.png"), left)
        cv2.imwrite(str(tmp_path / "right" / f"{p.stem}.png"), cv2.warpPerspective(left, H, left.shape[::-1]))
    code, text, err = run(capsys, "stereo", tmp_path, *BOARD, "--out", tmp_path / "calib.yaml")
    assert code == 0 and err == "", err
    assert "over 6 pairs" in text
    est = load_calib(tmp_path / "calib.yaml")
    assert np.abs(est.T_mm.numpy() - T_true).max() < 1.0  # mm
    dR = est.R.numpy() @ R_true.T
    print(f"T {est.T_mm.numpy().round(2)} mm (true {T_true}); rotation error "
          f"{np.degrees(np.arccos(np.clip((np.trace(dR) - 1) / 2, -1, 1))):.3f} deg")
    assert np.degrees(np.arccos(np.clip((np.trace(dR) - 1) / 2, -1, 1))) < 0.1


@pytest.fixture(scope="module")
def boards(tmp_path_factory):
    """Rendered, synchronised pairs of the scenes' rig (baseline ~110 mm, toed-in, distorted)."""
    rig = make_rig(SceneConfig(width=320, height=240))
    out = tmp_path_factory.mktemp("boards")
    write_board_pairs(out, rig, 10, Board((9, 6), 20.0), seed=1, distance_mm=(400.0, 700.0))
    return out, rig


def test_two_stage_stereo_recovers_the_baseline(boards, tmp_path, capsys):
    root, rig = boards
    board = ["--pattern", "9x6", "--square-mm", "20"]
    for side in ("left", "right"):
        assert run(capsys, "intrinsics", root / side, *board, "--out", tmp_path / f"{side}.yaml")[0] == 0
    out, sheet = tmp_path / "calib.yaml", tmp_path / "pairs.png"
    code, text, err = run(capsys, "stereo", root, *board, "--left-intrinsics", tmp_path / "left.yaml",
                          "--right-intrinsics", tmp_path / "right.yaml", "--out", out, "--corners", sheet)
    assert code == 0 and err == "", err
    assert "intrinsics held" in text
    est = load_calib(out)
    assert abs(est.baseline_mm / rig.baseline_mm - 1) < 0.01
    assert np.allclose(est.left.K.numpy(), load_intrinsics(tmp_path / "left.yaml").K)  # held, not refined
    pic = cv2.imread(str(sheet))  # 6 pairs (12 tiles) of 320 x 240 upscaled to 480 x 360, 4 per row
    assert pic.shape == (3 * (30 + 360) + 4 * 6, 4 * 480 + 5 * 6, 3)


def test_held_intrinsics_of_another_size(boards, intrinsics_files, tmp_path, capsys):
    root, _ = boards
    code, _, err = run(capsys, "stereo", root, "--pattern", "9x6", "--square-mm", "20",
                       "--left-intrinsics", intrinsics_files["cam01"], "--out", tmp_path / "c.yaml")
    assert_one_error(code, err, "cam01.yaml (--left-intrinsics) are for 653x1152 images", "320x240")


def test_error_paths(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    bad = tmp_path / "bad.yaml"
    bad.write_text("%YAML:1.0\nimage_width: 640\nimage_height: 480\n")
    cases = [
        (["intrinsics", tmp_path / "nowhere", *BOARD], "nowhere: no such folder, file or glob match"),
        (["intrinsics", tmp_path / "empty", *BOARD], "empty: no images"),
        (["intrinsics", f"{DATA}/cam01/cam01_0[12].jpg", "--pattern", "5x8", "--square-mm", "60"],
         "found in none of the 2 images"),
        (["stereo", DATA / "cam01", *BOARD], "expected a folder with left/ and right/"),
        (["stereo", DATA / "cam01", DATA / "cam02", *BOARD, "--left-intrinsics", bad],
         "missing key 'camera_matrix'"),
        (["stereo", DATA / "cam01", DATA / "cam02", *BOARD, "--left-intrinsics", tmp_path / "no.yaml"],
         "calibration file not found"),
    ]
    for argv, needle in cases:
        code, _, err = run(capsys, *argv, "--out", tmp_path / "x.yaml")
        assert_one_error(code, err, needle)
    for argv in (["intrinsics", DATA / "cam01", "--pattern", "4by7", "--square-mm", "60"],
                 ["intrinsics", DATA / "cam01", "--pattern", "4x7", "--square-mm", "-60"]):
        with pytest.raises(SystemExit) as exc:  # argparse: usage, then one error line, status 2
            main([str(a) for a in argv])
        assert exc.value.code == 2
        last = capsys.readouterr().err.strip().splitlines()[-1]
        assert last.startswith("python -m torchmocap.calibrate intrinsics: error: ")


def test_old_names_forward_to_calibrate_stereo(tmp_path, capsys, monkeypatch):
    """The old ``python -m torchmocap.calibration`` and ``scripts/calibrate_stereo.py`` (run as
    ``__main__``): the same stereo command."""
    few = f"{DATA}/cam01/cam01_0[134].jpg"
    argv = [few, few, *BOARD, "--out", str(tmp_path / "c.yaml")]
    assert old_main(argv) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 2 and "old name" in lines[0] and lines[1].startswith("error: baseline")
    script = Path(__file__).resolve().parents[1] / "scripts" / "calibrate_stereo.py"
    monkeypatch.setattr(sys, "argv", [str(script), *argv])
    with pytest.raises(SystemExit) as exc:
        runpy.run_path(str(script), run_name="__main__")
    assert exc.value.code == 2 and capsys.readouterr().err.strip().splitlines() == lines[1:]
