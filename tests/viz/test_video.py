"""MP4 writing (torchmocap.viz.video, the overlay writer): H.264 that browsers play, read back by
ffmpeg (imageio-ffmpeg's reader) and by OpenCV; the mp4v fallback; encoder errors."""
import struct

import cv2
import imageio_ffmpeg
import numpy as np
import pytest

from torchmocap.viz import video
from torchmocap.viz.overlay import OverlayWriter
from torchmocap.viz.video import VideoWriter, h264_available

def _frames(n=12, h=61, w=97):
    """Smooth gradients with a moving bright square: easy to encode, easy to compare."""
    y, x = np.mgrid[0:h, 0:w]
    out = []
    for i in range(n):
        f = np.stack([(x * 255 // (w - 1)), (y * 255 // (h - 1)), np.full_like(x, 40 + 10 * i)], -1).astype(np.uint8)
        f[10:26, 5 + 4 * i:21 + 4 * i] = (250, 250, 250)
        out.append(f)
    return out


def _read_ffmpeg(path):
    reader = imageio_ffmpeg.read_frames(str(path))
    meta = next(reader)
    w, h = meta["size"]
    frames = [np.frombuffer(b, np.uint8).reshape(h, w, 3) for b in reader]
    return meta, frames


def _top_level_boxes(path):
    """The MP4's top-level box types in file order (ISO base media file format)."""
    data, pos, boxes = path.read_bytes(), 0, []
    while pos + 8 <= len(data):
        size, kind = struct.unpack(">I4s", data[pos:pos + 8])
        if size == 1:
            size = struct.unpack(">Q", data[pos + 8:pos + 16])[0]
        boxes.append(kind.decode("latin-1"))
        if size < 8:
            break
        pos += size
    return boxes


def test_h264_is_available_from_imageio_ffmpeg():
    assert h264_available()  # the wheel's ffmpeg has libx264


def test_h264_round_trip_codec_size_faststart_and_pixels(tmp_path):
    frames = _frames()
    path = tmp_path / "v.mp4"
    calls = []
    w = VideoWriter(path, 10.0)
    for f in frames:
        w.write(f)
    w.close(progress=lambda done, total: calls.append((done, total)))
    assert w.codec == "h264" and w.size == (98, 62) and calls[-1] == (12, 12)
    meta, back = _read_ffmpeg(path)
    assert meta["codec"].startswith("h264") and meta["pix_fmt"].startswith("yuv420p")
    assert tuple(meta["size"]) == (98, 62)  # even width and height (97 x 61 padded)
    assert meta["fps"] == pytest.approx(10.0)
    assert len(back) == 12
    boxes = _top_level_boxes(path)
    assert boxes.index("moov") < boxes.index("mdat")  # +faststart: the index first
    # pixels within the codec's loss: mean |error| <= 2 levels, PSNR >= 35 dB (crf 18, yuv420p);
    # the padding repeats the last column and row
    for f, g in zip(frames, back):
        err = np.abs(g[:61, :97].astype(float) - f)
        assert err.mean() <= 2.0
        assert 10 * np.log10(255.0 ** 2 / np.mean(err ** 2)) >= 35.0
        assert np.abs(g[:61, 97].astype(float) - f[:, 96]).mean() <= 3.0
    # OpenCV's reader agrees on the count and the content
    cap = cv2.VideoCapture(str(path))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 12
    ok, bgr = cap.read()
    cap.release()
    assert ok and np.abs(bgr[:61, :97, ::-1].astype(float) - frames[0]).mean() <= 2.5


def test_mp4v_fallback_with_a_note(tmp_path, monkeypatch):
    monkeypatch.setattr(video, "h264_available", lambda: False)
    notes = []
    w = VideoWriter(tmp_path / "v.mp4", 10.0, note=notes.append)
    assert w.codec == "mp4v" and len(notes) == 1 and "mp4v" in notes[0] and "browsers" in notes[0]
    for f in _frames(6, 60, 96):
        w.write(f)
    w.close()
    meta, back = _read_ffmpeg(tmp_path / "v.mp4")
    assert meta["codec"].startswith("mpeg4") and len(back) == 6  # MPEG-4 Part 2
    with pytest.raises(RuntimeError, match="no H.264 encoder"):
        VideoWriter(tmp_path / "w.mp4", 10.0, codec="h264")


def test_bad_frames_and_a_dead_encoder_raise_naming_the_file(tmp_path):
    w = VideoWriter(tmp_path / "v.mp4", 10.0)
    with pytest.raises(ValueError, match="v.mp4: frames must be"):
        w.write(np.zeros((8, 8), np.uint8))
    w.write(np.zeros((8, 8, 3), np.uint8))
    with pytest.raises(ValueError, match="v.mp4: frame of 10x8 after frames of 8x8"):
        w.write(np.zeros((8, 10, 3), np.uint8))
    w.close()
    (tmp_path / "dir.mp4").mkdir()  # ffmpeg cannot open its output
    w = VideoWriter(tmp_path / "dir.mp4", 10.0)
    with pytest.raises(RuntimeError, match="dir.mp4: video encoding failed"):
        for f in _frames(40, 240, 320):
            w.write(f)
        w.close()
    with pytest.raises(ValueError, match="codec must be"):
        VideoWriter(tmp_path / "x.mp4", 10.0, codec="vp9")


@pytest.mark.parametrize("h,w,scale", [(120, 320, 2), (480, 1280, 1)])
def test_overlay_writer_scales_small_views(tmp_path, h, w, scale):
    ow = OverlayWriter(tmp_path / "o.mp4", 25.0, progress=scale == 1)  # the finishing bar (shown after 2 s)
    f = np.zeros((h, w, 3), np.uint8)
    f[:, : w // 2] = (200, 30, 30)
    for _ in range(3):
        ow.write(f)
    ow.close()
    meta, back = _read_ffmpeg(tmp_path / "o.mp4")
    assert ow.codec == "h264" and tuple(meta["size"]) == (w * scale, h * scale) and len(back) == 3
    assert np.abs(back[0][4:-4, 4:w * scale // 2 - 4].astype(float) - (200, 30, 30)).max() <= 6


def test_overlay_close_shows_a_bar_once_finishing_takes_2_s(tmp_path, monkeypatch, capsys):
    from torchmocap.viz import overlay

    clock = iter(np.arange(0.0, 100.0, 1.5))  # each look at the clock: 1.5 s later
    monkeypatch.setattr(overlay.time, "perf_counter", lambda: next(clock))
    ow = OverlayWriter(tmp_path / "o.mp4", 25.0)
    ow._video.close = lambda progress: [progress(d, 10) for d in (2, 6, 10)]  # the encoder's reports
    ow.close()
    err = capsys.readouterr().err
    assert "finishing o.mp4" in err and "10/10" in err and "2/10" not in err  # from the 2nd report (3 s) on
    quiet = OverlayWriter(tmp_path / "q.mp4", 25.0, progress=False)
    quiet._video.close = lambda progress: [progress(d, 10) for d in (2, 6, 10)]
    quiet.close()
    assert capsys.readouterr().err == ""
