"""Stereo calibration on chessboard pairs rendered with a known rig (torchmocap.synth.chessboard):
the rig recovered, rejected pairs, and the zero-baseline and synchronisation checks."""
import cv2
import numpy as np
import pytest
import torch

from torchmocap.calibrate import main
from torchmocap.geometry import CalibrationError, load_calib
from torchmocap.geometry.calibration import (SYNC_RATIO, board_points, calibrate_stereo, find_corners,
                                            list_image_pairs)
from torchmocap.synth.chessboard import Board, BoardRenderer, random_board_poses, write_board_pairs
from torchmocap.synth.scene import SceneConfig, make_rig

BOARD = Board((9, 6), 20.0)


@pytest.fixture(scope="module")
def rig():
    return make_rig(SceneConfig(width=320, height=240))  # the scenes' rig: toed-in, mild distortion


@pytest.fixture(scope="module")
def boards(tmp_path_factory, rig):
    out = tmp_path_factory.mktemp("boards")
    write_board_pairs(out, rig, 12, BOARD, seed=0, distance_mm=(400.0, 700.0))
    blank = np.full((240, 320), 120, np.uint8)  # a pair without the board
    cv2.imwrite(str(out / "left" / "099.png"), blank)
    cv2.imwrite(str(out / "right" / "099.png"), blank)
    return out


def test_renderer_puts_corners_where_the_rig_projects_them(rig):
    R, t = random_board_poses(rig, BOARD, 1, seed=3)[0]
    left, right = BoardRenderer(rig, BOARD, supersample=4).render(R, t)
    truth = rig.project(torch.as_tensor(BOARD.corners_mm() @ R.T + t)).numpy()  # [P, 2 cams, 2]
    for c, img in enumerate((left, right)):
        found = find_corners(img, BOARD.pattern)
        assert found is not None
        if np.linalg.norm(found[0] - truth[0, c]) > np.linalg.norm(found[-1] - truth[0, c]):
            found = found[::-1]
        assert np.abs(found - truth[:, c]).max() < 0.3  # antialiased edges: subpixel corners


def test_calibration_recovers_the_rig(boards, rig, capsys):
    out = boards / "calib.yaml"
    pic = boards / "corners.png"
    assert main(["stereo", str(boards), "--pattern", "9x6", "--square-mm", "20", "--out", str(out),
                 "--corners", str(pic)]) == 0
    # the first 6 of 12 used pairs, left and right tiles 480 px wide (320 x 240 scaled by 1.5), 4 tiles a row
    assert cv2.imread(str(pic)).shape == (3 * (30 + 360) + 4 * 6, 4 * 480 + 5 * 6, 3)
    text = capsys.readouterr().out
    assert "RMS reprojection error" in text and "rejected" in text and "099.png" in text
    est = load_calib(out)
    assert (est.width, est.height) == (320, 240)
    baseline_err = abs(est.baseline_mm / rig.baseline_mm - 1)
    focal_err = max(abs(est.left.K[0, 0] / rig.left.K[0, 0] - 1), abs(est.left.K[1, 1] / rig.left.K[1, 1] - 1),
                    abs(est.right.K[0, 0] / rig.right.K[0, 0] - 1), abs(est.right.K[1, 1] / rig.right.K[1, 1] - 1))
    print(f"baseline error {100 * baseline_err:.2f} %, focal error {100 * float(focal_err):.2f} %")
    assert baseline_err < 0.01 and focal_err < 0.01
    # the relative rotation too (the true one is ~0.95 deg): within 0.25 deg
    dR = est.R.numpy() @ rig.R.numpy().T
    assert np.degrees(np.arccos(np.clip((np.trace(dR) - 1) / 2, -1, 1))) < 0.25
    # the distortion model reprojects: triangulating true corners' pixels gives the right depth
    X = torch.tensor([[100.0, -50.0, 600.0]], dtype=torch.float64)
    uv = rig.project(X)
    assert torch.linalg.norm(est.triangulate(uv[:, 0], uv[:, 1]) - X) < 3.0


def test_rejected_pairs_and_errors(boards, rig):
    pairs = list_image_pairs(boards / "left", boards / "right")
    imgs = [(cv2.imread(str(a), 0), cv2.imread(str(b), 0)) for a, b in pairs[:4] + pairs[-1:]]
    # hide the board in one right image
    imgs[1] = (imgs[1][0], np.full_like(imgs[1][1], 90))
    res = calibrate_stereo([a for a, _ in imgs], [b for _, b in imgs], (9, 6), 20.0,
                           names=["a", "b", "c", "d", "blank"])
    assert res.used == ["a", "c", "d"]
    assert res.rejected == [("b", "board (9x6 inner corners) not found in the right image"),
                            ("blank", "board (9x6 inner corners) not found in either image")]
    with pytest.raises(CalibrationError, match="only 1 of 2 pairs"):
        calibrate_stereo([a for a, _ in imgs[:2]], [b for _, b in imgs[:2]], (9, 6), 20.0)
    with pytest.raises(CalibrationError, match="found in none of the 2 pairs: check the pattern"):
        calibrate_stereo([a for a, _ in imgs[:2]], [b for _, b in imgs[:2]], (8, 6), 20.0)
    with pytest.raises(CalibrationError, match="nowhere: no such folder"):
        list_image_pairs(boards / "nowhere", boards / "right")
    assert board_points((3, 2), 10.0).tolist()[4] == [10.0, 10.0, 0.0]


def test_cli_reports_bad_input(tmp_path, capsys):
    (tmp_path / "left").mkdir()
    (tmp_path / "right").mkdir()
    assert main(["stereo", str(tmp_path), "--square-mm", "25"]) == 2
    assert "left: no images" in capsys.readouterr().err
    assert main(["stereo", str(tmp_path / "left"), "--square-mm", "25"]) == 2
    assert "expected a folder with left/ and right/" in capsys.readouterr().err


@pytest.fixture(scope="module")
def pair_images(boards):
    pairs = list_image_pairs(boards / "left", boards / "right")[:8]
    return [cv2.imread(str(a), 0) for a, _ in pairs], [cv2.imread(str(b), 0) for _, b in pairs]


def test_k3_is_free_unless_fixed(pair_images):
    left, right = pair_images
    free = calibrate_stereo(left, right, (9, 6), 20.0)
    fixed = calibrate_stereo(left, right, (9, 6), 20.0, fix_k3=True)
    assert free.rig.left.dist[4] != 0.0 and free.rig.right.dist[4] != 0.0
    assert fixed.rig.left.dist[4] == 0.0 and fixed.rig.right.dist[4] == 0.0
    assert free.refined and free.rms_px < 0.2 and free.warnings == []


def test_shuffled_pairs_are_unsynchronised(pair_images, rig):
    left, right = pair_images
    shuffled = right[1:] + right[:1]  # every right image from another moment
    with pytest.raises(CalibrationError, match="not synchronised") as exc:
        calibrate_stereo(left, shuffled, (9, 6), 20.0)
    assert "--force" in str(exc.value)
    res = calibrate_stereo(left, shuffled, (9, 6), 20.0, force=True)
    assert res.rms_held_px > SYNC_RATIO * max(res.rms_left_px, res.rms_right_px)
    assert not res.refined and len(res.warnings) == 1 and "not synchronised" in res.warnings[0]
    # synchronised pairs pass the same rule by a wide margin (the renderer's pairs: ~1 x)
    ok = calibrate_stereo(left, right, (9, 6), 20.0)
    assert ok.rms_held_px < 2 * max(ok.rms_left_px, ok.rms_right_px)


def test_same_images_for_both_cameras(pair_images):
    left, _ = pair_images
    with pytest.raises(CalibrationError, match=r"baseline .* the same images for both cameras\?"):
        calibrate_stereo(left, left, (9, 6), 20.0)
