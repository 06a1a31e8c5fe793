"""The sequence reader: layout, truth files, and one clear error per broken folder."""
import shutil
import warnings

import cv2
import numpy as np
import pytest

from torchmocap.body import JOINT_NAMES
from torchmocap.geometry import StereoRig, save_calib
from torchmocap.sources import Frame, SequenceError, open_sequence

W, H, T = 64, 48, 5


def _write_seq(root, n=T, size=(W, H), video=False, fps=25.0):
    root.mkdir(parents=True, exist_ok=True)
    save_calib(StereoRig.paper_default(W, H), root / "calib.yaml")
    (root / "meta.yaml").write_text(f"fps: {fps}\n")
    rng = np.random.default_rng(0)
    imgs = [[rng.integers(0, 256, (size[1], size[0], 3), dtype=np.uint8) for _ in range(n)] for _ in range(2)]
    if video:
        for side, frames in zip(("left", "right"), imgs):
            wr = cv2.VideoWriter(str(root / f"{side}.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), fps, size)
            assert wr.isOpened()
            for im in frames:
                wr.write(im)
            wr.release()
    else:
        for side, frames in zip(("left", "right"), imgs):
            (root / side).mkdir(exist_ok=True)
            for i, im in enumerate(frames):
                cv2.imwrite(str(root / side / f"{i:06d}.png"), im)
    return imgs


def test_reads_png_folders_as_rgb(tmp_path):
    imgs = _write_seq(tmp_path / "seq")
    seq = open_sequence(tmp_path / "seq")
    assert seq.num_frames == T and len(seq) == T
    assert seq.fps == 25.0 and seq.image_size == (W, H)
    assert seq.truth_joints_mm is None and seq.truth_poses is None and seq.truth_rig_poses is None
    frames = list(seq)
    assert [f.index for f in frames] == list(range(T))
    assert frames[2].time_s == pytest.approx(2 / 25.0)
    f = frames[3]
    assert isinstance(f, Frame) and not f.missing
    assert f.left.dtype == np.uint8 and f.left.shape == (H, W, 3)
    np.testing.assert_array_equal(f.left, imgs[0][3][..., ::-1])  # written BGR, read RGB
    np.testing.assert_array_equal(f.right, imgs[1][3][..., ::-1])
    assert seq.subject.shoulder_width > 0  # defaults without subject.yaml


def test_reads_videos(tmp_path):
    _write_seq(tmp_path / "seq", video=True)
    with open_sequence(tmp_path / "seq") as seq:
        assert seq.num_frames == T
        frames = list(seq.frames())
        assert all(not f.missing and f.left.shape == (H, W, 3) for f in frames)
        assert seq[1].left.shape == (H, W, 3)  # random access


def test_truth_files(tmp_path):
    _write_seq(tmp_path / "seq")
    truth = tmp_path / "seq" / "truth"
    truth.mkdir()
    rows = ["frame,joint,x_mm,y_mm,z_mm"]
    for f in range(T):
        for j, name in enumerate(JOINT_NAMES):
            rows.append(f"{f},{name},{f},{j},{2500 + f}")
    (truth / "joints.csv").write_text("\n".join(rows) + "\n")
    (truth / "poses.csv").write_text("frame,a,b\n" + "".join(f"{f},{0.1 * f},{f}\n" for f in range(T)))
    seq = open_sequence(tmp_path / "seq")
    J = seq.truth_joints_mm
    assert J.shape == (T, 11, 3)
    assert J[3, 4].tolist() == [3.0, 4.0, 2503.0]
    names, q = seq.truth_poses
    assert names == ["a", "b"] and q.shape == (T, 2) and q[2, 0] == pytest.approx(0.2)


def test_missing_calibration(tmp_path):
    _write_seq(tmp_path / "seq")
    (tmp_path / "seq" / "calib.yaml").unlink()
    with pytest.raises(SequenceError, match="calib.yaml"):
        open_sequence(tmp_path / "seq")


def test_bad_calibration_is_a_sequence_error(tmp_path):
    _write_seq(tmp_path / "seq")
    (tmp_path / "seq" / "calib.yaml").write_text("%YAML:1.0\n---\nimage_width: 64\n")
    with pytest.raises(SequenceError, match="calib.yaml.*image_height"):
        open_sequence(tmp_path / "seq")


def test_mismatched_frame_counts(tmp_path):
    _write_seq(tmp_path / "seq")
    (tmp_path / "seq" / "right" / f"{T - 1:06d}.png").unlink()
    with pytest.raises(SequenceError, match=rf"left/{T - 1:06d}.png: frame number {T - 1} has no image in .*right/ "
                                            rf"\(left/ has {T} frames numbered 0-{T - 1}, right/ has {T - 1}"):
        open_sequence(tmp_path / "seq")


def test_mismatched_video_counts(tmp_path):
    _write_seq(tmp_path / "a", video=True, n=T)
    _write_seq(tmp_path / "b", video=True, n=T - 2)
    shutil.copy(tmp_path / "b" / "right.mp4", tmp_path / "a" / "right.mp4")
    with pytest.raises(SequenceError, match="left.mp4 has 5 frames but right.mp4 has 3"):
        open_sequence(tmp_path / "a")


def test_wrong_image_size(tmp_path):
    _write_seq(tmp_path / "seq")
    bad = tmp_path / "seq" / "left" / "000002.png"
    cv2.imwrite(str(bad), np.zeros((H + 2, W, 3), np.uint8))
    with pytest.raises(SequenceError) as err:
        open_sequence(tmp_path / "seq")
    msg = str(err.value)
    assert "000002.png" in msg and f"{W}x{H + 2}" in msg and f"{W}x{H}" in msg


def test_wrong_size_everywhere(tmp_path):
    _write_seq(tmp_path / "seq", size=(W * 2, H * 2))
    with pytest.raises(SequenceError, match="000000.png: image is 128x96"):
        open_sequence(tmp_path / "seq")


def test_no_frames(tmp_path):
    (tmp_path / "seq").mkdir()
    save_calib(StereoRig.paper_default(W, H), tmp_path / "seq" / "calib.yaml")
    with pytest.raises(SequenceError, match="no frames"):
        open_sequence(tmp_path / "seq")
    with pytest.raises(SequenceError, match="no such sequence folder"):
        open_sequence(tmp_path / "nothing")


def test_corrupt_frame_warns_and_is_missing(tmp_path):
    _write_seq(tmp_path / "seq")
    bad = tmp_path / "seq" / "right" / "000002.png"
    bad.write_bytes(b"\x89PNG\r\n\x1a\n" + b"garbage" * 10)
    seq = open_sequence(tmp_path / "seq")
    with pytest.warns(UserWarning, match="000002.png"):
        frames = list(seq)
    assert len(frames) == T
    assert frames[2].missing and frames[2].left is None and frames[2].right is None
    assert not any(f.missing for i, f in enumerate(frames) if i != 2)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert not seq[1].missing


def test_read_ahead_warns_of_a_corrupt_frame_when_that_frame_is_taken(tmp_path):
    """Through the read-ahead thread (what ``track`` reads a folder with): the same frames as
    reading on the caller's thread, the warning naming the file raised on the caller's thread
    when frame 2 comes out (the reader has decoded the frames after it by then), not before."""
    import threading
    import time

    from torchmocap.sources import ReadAhead

    imgs = _write_seq(tmp_path / "seq")
    (tmp_path / "seq" / "right" / "000002.png").write_bytes(b"\x89PNG\r\n\x1a\n" + b"garbage" * 10)
    ra = ReadAhead(open_sequence(tmp_path / "seq"), depth=T)
    seen, lefts = [], {}  # (frame index taken, warning messages so far, missing); images
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        for f in ra.frames():
            time.sleep(0.05)  # the reader runs ahead meanwhile
            seen.append((f.index, [str(w.message) for w in caught], f.missing))
            lefts[f.index] = f.left
    assert [i for i, _, _ in seen] == list(range(T))
    assert [m for _, m, _ in seen[:2]] == [[], []]  # frames 0 and 1: no warning yet
    for _, messages, _ in seen[2:]:
        assert len(messages) == 1 and "000002.png" in messages[0] and "frame 2 is marked missing" in messages[0]
    assert [missing for _, _, missing in seen] == [False, False, True, False, False]
    for i in (0, 1, 3, 4):
        np.testing.assert_array_equal(lefts[i], imgs[0][i][..., ::-1])
    assert not ra.running and threading.current_thread() is threading.main_thread()


def test_read_ahead_raises_a_wrong_sized_frame_at_that_frame(tmp_path):
    from torchmocap.sources import ReadAhead

    _write_seq(tmp_path / "seq")
    seq = open_sequence(tmp_path / "seq")
    cv2.imwrite(str(tmp_path / "seq" / "left" / "000003.png"), np.zeros((H, W + 2, 3), np.uint8))  # after opening
    taken = []
    with pytest.raises(SequenceError, match=r"000003\.png: image is 66x48"):
        for f in ReadAhead(seq, depth=T).frames():
            taken.append(f.index)
    assert taken == [0, 1, 2]
