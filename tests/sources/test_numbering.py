"""Frame pairing by the number in the file names, gaps, videos that decode fewer frames than their
header claims, and images without colour."""
import csv
import struct
import warnings
from pathlib import Path

import cv2
import numpy as np
import pytest

from conftest import fixed_colours_config
from torchmocap.geometry import StereoRig, save_calib
from torchmocap.sources import SequenceError, SideBySideSource, open_sequence
from torchmocap.sources.numbering import frame_number

W, H = 64, 48


def _image(number: int, side: int) -> np.ndarray:
    """A BGR image that encodes its frame number and camera in its pixels (lossless in PNG)."""
    img = np.zeros((H, W, 3), np.uint8)
    img[..., 0] = number % 256
    img[..., 1] = 60 + 100 * side
    img[..., 2] = 200
    return img


def _seq(root: Path, left_names, right_names) -> Path:
    """A sequence whose left/ and right/ hold ``{name: number}`` files encoding that number."""
    root.mkdir(parents=True, exist_ok=True)
    save_calib(StereoRig.paper_default(W, H), root / "calib.yaml")
    for side, names in enumerate((left_names, right_names)):
        folder = root / ("left", "right")[side]
        folder.mkdir(exist_ok=True)
        for name, number in names.items():
            cv2.imwrite(str(folder / name), _image(number, side))
    return root


def _number_of(rgb: np.ndarray) -> int:
    return int(rgb[0, 0, 2])  # written BGR, read RGB: blue channel last


@pytest.mark.parametrize("name, number", [("000123.png", 123), ("frame_12.jpg", 12), ("left_0007.png", 7),
                                          ("cam1_0042.png", 42), ("7.png", 7), ("shot12_v2.png", 2)])
def test_frame_number_is_the_last_run_of_digits(name, number):
    assert frame_number(Path(name)) == number


def test_unpadded_names_pair_in_numeric_order(tmp_path):
    n = 12  # as text: 0, 1, 10, 11, 2, ...
    seq = open_sequence(_seq(tmp_path / "s", {f"{i}.png": i for i in range(n)},
                             {f"right_{i:04d}.png": i for i in range(n)}))
    assert seq.num_frames == n and seq.frame_numbers == list(range(n))
    for f in seq:
        assert _number_of(f.left) == f.index and _number_of(f.right) == f.index
        assert f.left[0, 0, 1] == 60 and f.right[0, 0, 1] == 160


def test_numbering_may_start_anywhere(tmp_path):
    names = {f"{i:06d}.png": i for i in range(5, 9)}
    seq = open_sequence(_seq(tmp_path / "s", names, names))
    assert seq.frame_numbers == [5, 6, 7, 8]
    assert [_number_of(f.left) for f in seq] == [5, 6, 7, 8]


def test_gap_in_both_folders_is_an_error_naming_the_file_after_it(tmp_path):
    names = {f"{i:06d}.png": i for i in (0, 1, 2, 5, 6)}
    with pytest.raises(SequenceError, match=r"left/000005.png: the frame numbers jump from 2 \(000002.png\) to 5: "
                                            r"frames 3-4 are missing.*--allow-gaps"):
        open_sequence(_seq(tmp_path / "s", names, names))


def test_number_in_one_camera_only_is_an_error_naming_it(tmp_path):
    left = {f"{i:06d}.png": i for i in range(6)}
    right = {k: v for k, v in left.items() if v != 3}
    with pytest.raises(SequenceError, match=r"left/000003.png: frame number 3 has no image in .*right/"):
        open_sequence(_seq(tmp_path / "s", left, right))
    left2 = {k: v for k, v in left.items() if v != 2}
    with pytest.raises(SequenceError, match=r"right/000002.png: frame number 2 has no image in .*left/"):
        open_sequence(_seq(tmp_path / "t", left2, left))


def test_right_folder_offset_by_one_is_an_error(tmp_path):
    left = {f"{i:06d}.png": i for i in range(5)}
    right = {f"{i + 1:06d}.png": i + 1 for i in range(5)}
    with pytest.raises(SequenceError, match=r"right/000001.png: right/ is numbered from 1 but left/ from 0 "
                                            r"\(000000.png\): every right number is the left number \+1"):
        open_sequence(_seq(tmp_path / "s", left, right))


def test_name_without_number_and_duplicate_numbers(tmp_path):
    names = {f"{i:06d}.png": i for i in range(3)}
    root = _seq(tmp_path / "s", names, names)
    cv2.imwrite(str(root / "left" / "preview.png"), _image(0, 0))
    with pytest.raises(SequenceError, match=r"left/preview.png: no frame number in the file name"):
        open_sequence(root)
    (root / "left" / "preview.png").unlink()
    (root / "left" / "._000001.png").write_bytes(b"\x00\x05\x16\x07")  # macOS metadata: skipped
    assert open_sequence(root).num_frames == 3
    cv2.imwrite(str(root / "right" / "2.png"), _image(2, 1))
    with pytest.raises(SequenceError, match=r"right/2.png: frame number 2 again \(also 000002.png\)"):
        open_sequence(root)


def test_allow_gaps_delivers_missing_frames(tmp_path):
    left = {f"{i:06d}.png": i for i in (0, 1, 2, 4, 5)}
    right = {f"{i:06d}.png": i for i in (0, 2, 4, 5)}
    root = _seq(tmp_path / "s", left, right)
    with pytest.warns(UserWarning, match=r"2 frame numbers lack an image in left/ or right/ \(first: 1\)"):
        seq = open_sequence(root, allow_gaps=True)
    assert seq.num_frames == 6 and seq.frame_numbers == list(range(6))
    with pytest.warns(UserWarning) as record:
        frames = list(seq)
    assert [f.missing for f in frames] == [False, True, False, True, False, False]
    messages = [str(w.message) for w in record]
    assert any("right: no image numbered 1" in m and "marked missing" in m for m in messages)
    assert any("left: no image numbered 3" in m for m in messages)
    for f in frames:
        if not f.missing:
            assert _number_of(f.left) == f.index == _number_of(f.right)


def test_track_cli_gap_error_and_allow_gaps(tmp_path, capsys):
    from torchmocap.track import main

    left = {f"{i:06d}.png": i for i in range(4)}
    right = {k: v for k, v in left.items() if v != 1}
    root = _seq(tmp_path / "s", left, right)
    out = tmp_path / "out"
    assert main([str(root), "--out", str(out), "--particles", "20", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "left/000001.png: frame number 1 has no image" in err
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert main([str(root), "--out", str(tmp_path / "out2"), "--particles", "20", "--quiet", "--allow-gaps",
                     "--config", fixed_colours_config(tmp_path)]) == 0  # nobody in the frames: no colour search
    lines = (tmp_path / "out2" / "poses.csv").read_text().splitlines()
    assert len(lines) == 1 + 4 and [line.split(",")[0] for line in lines[1:]] == ["0", "1", "2", "3"]
    with open(tmp_path / "out2" / "joints.csv", newline="") as fh:
        states = {(row["frame"], row["state"]) for row in csv.DictReader(fh)}
    assert ("1", "missing") in states and not any(f != "1" and st == "missing" for f, st in states)


def _truncated_mp4(path: Path, n: int, size=(W, H)) -> None:
    """An mp4 whose header (moov) lists ``n`` frames but whose data (mdat) holds about half."""
    wr = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 25.0, size)
    for i in range(n):
        img = np.zeros((size[1], size[0], 3), np.uint8)
        img[..., 0], img[..., 2] = 20 + 10 * i, 200
        wr.write(img)
    wr.release()
    data = path.read_bytes()
    start = data.index(b"mdat") - 4
    length = struct.unpack(">I", data[start:start + 4])[0]
    cut = length // 2
    data = data[:start + length - cut] + data[start + length:]
    path.write_bytes(data[:start] + struct.pack(">I", length - cut) + data[start + 4:])


def _decodable(path: Path) -> int:
    cap = cv2.VideoCapture(str(path))
    n = 0
    while cap.read()[0]:
        n += 1
    return n


def test_video_that_decodes_fewer_frames_than_its_header_claims(tmp_path):
    root = tmp_path / "v"
    root.mkdir()
    save_calib(StereoRig.paper_default(W, H), root / "calib.yaml")
    for side in ("left", "right"):
        _truncated_mp4(root / f"{side}.mp4", 10)
    claimed = int(cv2.VideoCapture(str(root / "left.mp4")).get(cv2.CAP_PROP_FRAME_COUNT))
    decoded = _decodable(root / "left.mp4")
    assert claimed == 10 and 0 < decoded < 10  # the file is what the test means
    with pytest.warns(UserWarning) as record:
        seq = open_sequence(root)
    for side in ("left", "right"):  # one warning per video
        assert any(f"{side}.mp4: the video's header claims 10 frames but {decoded} decode" in str(w.message)
                   for w in record)
    assert seq.num_frames == decoded
    frames = list(seq)
    assert len(frames) == decoded and not any(f.missing for f in frames)


def test_side_by_side_that_decodes_fewer_frames(tmp_path):
    calib = tmp_path / "calib.yaml"
    save_calib(StereoRig.paper_default(W, H), calib)
    path = tmp_path / "sbs.mp4"
    _truncated_mp4(path, 10, (2 * W, H))
    decoded = _decodable(path)
    with pytest.warns(UserWarning, match=rf"sbs.mp4: the video's header claims 10 frames but {decoded} decode"):
        src = SideBySideSource(path, calib)
    assert src.num_frames == decoded and len(list(src.frames())) == decoded


def _colourless_seq(root: Path, make) -> Path:
    names = {f"{i:06d}.png": i for i in range(3)}
    root = _seq(root, names, names)
    for i in range(3):
        cv2.imwrite(str(root / "left" / f"{i:06d}.png"), make(_image(i, 0)))
    return root


@pytest.mark.parametrize("make", [
    lambda bgr: cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY),  # a grey file
    lambda bgr: cv2.cvtColor(cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY), cv2.COLOR_GRAY2BGR),  # RGB with R == G == B
    lambda bgr: (0.96 * cv2.cvtColor(cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY), cv2.COLOR_GRAY2BGR)
                 + 0.04 * bgr).astype(np.uint8),  # 4% of the colour left
], ids=["grey", "r=g=b", "desaturated"])
def test_images_without_colour_are_an_error_naming_the_folder(tmp_path, make):
    root = _colourless_seq(tmp_path / "s", make)
    with pytest.raises(SequenceError, match=r"/left: the images have no colour .*the tracker needs colour images: "
                                            r"the shirt and skin are found by colour"):
        open_sequence(root)


def test_one_grey_frame_is_no_reason_to_stop(tmp_path):
    names = {f"{i:06d}.png": i for i in range(3)}
    root = _seq(tmp_path / "s", names, names)
    cv2.imwrite(str(root / "left" / "000000.png"), np.zeros((H, W, 3), np.uint8))  # a lens cap
    assert open_sequence(root).num_frames == 3


def test_grey_videos_are_an_error_naming_the_video(tmp_path):
    calib = tmp_path / "calib.yaml"
    save_calib(StereoRig.paper_default(W, H), calib)
    path = tmp_path / "grey.avi"
    wr = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 25.0, (2 * W, H))
    for i in range(3):
        img = np.full((H, 2 * W, 3), 40 + 30 * i, np.uint8)
        img[:, :W] = (200, 60, 30)  # the left half has colour, the right none
        wr.write(img)
    wr.release()
    with pytest.raises(SequenceError, match=r"grey.avi \(right half\): the images have no colour"):
        SideBySideSource(path, calib)
    root = tmp_path / "v"
    root.mkdir()
    save_calib(StereoRig.paper_default(W, H), root / "calib.yaml")
    for side in ("left", "right"):
        wr = cv2.VideoWriter(str(root / f"{side}.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), 25.0, (W, H))
        for i in range(3):
            wr.write(np.full((H, W, 3), (200, 60, 30) if side == "left" else (90, 90, 90), np.uint8))
        wr.release()
    with pytest.raises(SequenceError, match=r"right.mp4: the images have no colour"):
        open_sequence(root)


def test_numbers_that_jump_like_time_stamps_are_an_error_before_any_range_is_built(tmp_path):
    import time

    names = {"000100.png": 0, "000101.png": 1, "20240101120000.png": 2}
    root = _seq(tmp_path / "s", names, names)
    t0 = time.perf_counter()
    for allow_gaps in (False, True):
        with pytest.raises(SequenceError, match=r"20240101120000\.png: the frame numbers jump from "
                                                r"101 .* are the numbers time stamps"):
            open_sequence(root, allow_gaps=allow_gaps)
    assert time.perf_counter() - t0 < 5.0  # no range of ~10^5 numbers per camera and no frame read
