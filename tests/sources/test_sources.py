"""Frame sources: side-by-side video, live cameras (fake captures, a video opened as a device),
the read-ahead thread (order, errors, shutdown) and the debug maps."""
import threading
import time

import cv2
import numpy as np
import pytest

from conftest import fixed_colours_config
from torchmocap.geometry import StereoRig, save_calib
from torchmocap.imaging.colors import ColorError
from torchmocap.sources import (DebugMaps, Frame, LiveStereoSource, ReadAhead, SequenceError, SideBySideSource,
                               read_left_image)

W, H = 64, 48


def _pair(i):
    """Two distinct flat-colour BGR images for frame i (survive mp4 compression)."""
    left = np.full((H, W, 3), (20 + 20 * i, 40, 200), np.uint8)
    right = np.full((H, W, 3), (200, 40 + 20 * i, 20), np.uint8)
    return left, right


@pytest.fixture
def calib(tmp_path):
    path = tmp_path / "calib.yaml"
    save_calib(StereoRig.paper_default(W, H), path)
    return path


def test_side_by_side_video_splits_views(tmp_path, calib):
    path = tmp_path / "sbs.mp4"
    wr = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 25.0, (2 * W, H))
    assert wr.isOpened()
    for i in range(4):
        wr.write(np.concatenate(_pair(i), axis=1))
    wr.release()
    with SideBySideSource(path, calib) as src:
        assert src.num_frames == 4 and src.fps == pytest.approx(25.0)
        frames = list(src.frames())
        assert [f.index for f in frames] == [0, 1, 2, 3]
        assert frames[1].time_s == pytest.approx(1 / 25.0)
        for i, f in enumerate(frames):
            assert isinstance(f, Frame) and not f.missing and f.left.shape == (H, W, 3)
            left, right = _pair(i)
            # read back as RGB; mp4 is lossy: compare mean colours of the view centres
            assert np.abs(f.left[8:-8, 8:-8].mean((0, 1)) - left[0, 0, ::-1]).max() < 12
            assert np.abs(f.right[8:-8, 8:-8].mean((0, 1)) - right[0, 0, ::-1]).max() < 12
        assert np.abs(src[2].left.astype(int) - frames[2].left).max() < 3  # random access
        assert str(src) == str(path)


def test_side_by_side_errors_name_the_file(tmp_path, calib):
    path = tmp_path / "narrow.mp4"
    wr = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 25.0, (W, H))
    wr.write(_pair(0)[0])
    wr.release()
    with pytest.raises(SequenceError, match=r"narrow\.mp4: video is 64x48.*must be 128x48"):
        SideBySideSource(path, calib)
    with pytest.raises(SequenceError, match=r"missing\.mp4: no such video"):
        SideBySideSource(tmp_path / "missing.mp4", calib)
    (tmp_path / "junk.mp4").write_bytes(b"not a video")
    with pytest.raises(SequenceError, match=r"junk\.mp4"):
        SideBySideSource(tmp_path / "junk.mp4", calib)


def test_read_left_image_of_an_image_and_a_side_by_side_video(tmp_path):
    left, right = _pair(1)
    png = tmp_path / "one.png"
    cv2.imwrite(str(png), left)
    assert np.array_equal(read_left_image(png, 7), left[..., ::-1])  # RGB; the frame number is ignored
    path = tmp_path / "sbs.avi"
    wr = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 25.0, (2 * W, H))
    for i in range(3):
        wr.write(np.concatenate(_pair(i), axis=1))
    wr.release()
    img = read_left_image(path, 2, side_by_side=True)
    assert img.shape == (H, W, 3)
    assert np.abs(img[8:-8, 8:-8].mean((0, 1)) - _pair(2)[0][0, 0, ::-1]).max() < 12
    with pytest.raises(ColorError, match=r"--frame 5 is out of range \(the video has 3 frames\)"):
        read_left_image(path, 5)
    with pytest.raises(ColorError, match=r"nope\.png: no such"):
        read_left_image(tmp_path / "nope.png", 0)


class FakeCapture:
    """cv2.VideoCapture stand-in: delivers BGR frames, fails on chosen reads, advances a clock."""

    def __init__(self, index, frames=6, fail_at=(), clock=None, size=(W, H), opened=True):
        self.index, self.n, self.fail_at, self.clock, self.size, self.opened = index, frames, set(fail_at), clock, size, opened
        self.i = -1
        self.released = False
        self.props = {}

    def isOpened(self):
        return self.opened

    def set(self, prop, value):
        self.props[prop] = value
        return True

    def get(self, prop):
        return 30.0 if prop == cv2.CAP_PROP_FPS else 0.0

    def grab(self):
        self.i += 1
        if self.clock is not None and self.index == 0:
            self.clock.tick()
        return self.i < self.n and self.i not in self.fail_at

    def retrieve(self):
        w, h = self.size
        img = np.full((h, w, 3), (self.i, 100 + self.index, 7), np.uint8)
        return True, img

    def release(self):
        self.released = True


class FakeClock:
    """1/30 s per grab, with one long stall (a slow consumer) before the 4th frame."""

    def __init__(self):
        self.t, self.k = 0.0, 0

    def tick(self):
        self.k += 1
        self.t += 4 / 30.0 if self.k == 4 else 1 / 30.0

    def __call__(self):
        return self.t


def test_live_cameras_count_drops_and_rate(calib, capsys):
    clock = FakeClock()
    caps = {}

    def factory(idx):
        caps[idx] = FakeCapture(idx, frames=8, fail_at={2} if idx == 1 else (), clock=clock)
        return caps[idx]

    src = LiveStereoSource(0, 1, calib, capture_factory=factory, max_frames=5, clock=clock)
    frames = list(src.frames())
    assert [f.index for f in frames] == [0, 1, 2, 3, 4]
    # grab 2 failed on the right camera: that frame was skipped; frame 3 of the cameras is ours 2
    assert [int(f.left[0, 0, 2]) for f in frames] == [0, 1, 3, 4, 5]  # BGR (i, ., 7) read as RGB
    assert int(frames[0].right[0, 0, 1]) == 101
    assert frames[0].time_s == 0.0
    # drops: 1 failed read + the 4/30 s stall (3 camera frames missed)
    assert src.dropped == 1 + 3
    assert src.achieved_fps == pytest.approx(4 / (frames[-1].time_s - frames[0].time_s))
    src.close()
    assert all(c.released for c in caps.values())
    assert caps[0].props[cv2.CAP_PROP_FRAME_WIDTH] == W
    out = capsys.readouterr().out
    assert "5 frames" in out and "Hz achieved" in out and "4 frames dropped" in out


def test_live_camera_errors(calib):
    with pytest.raises(SequenceError, match=r"camera 1 \(right\): cannot open"):
        LiveStereoSource(0, 1, calib, capture_factory=lambda i: FakeCapture(i, opened=i == 0), log=None)
    src = LiveStereoSource(0, 1, calib, capture_factory=lambda i: FakeCapture(i, frames=0), max_failures=3, log=None)
    with pytest.raises(SequenceError, match="3 reads in a row failed, no frame delivered"):
        list(src.frames())
    src = LiveStereoSource(0, 1, calib, capture_factory=lambda i: FakeCapture(i, size=(32, 24)), log=None)
    with pytest.raises(SequenceError, match=r"camera 0: image is 32x24, but .*calib\.yaml says 64x48"):
        next(iter(src.frames()))


def test_live_source_reads_a_video_file_as_a_device(tmp_path, calib):
    for side in (0, 1):
        wr = cv2.VideoWriter(str(tmp_path / f"cam{side}.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), 30.0, (W, H))
        for i in range(3):
            wr.write(_pair(i)[side])
        wr.release()
    src = LiveStereoSource(str(tmp_path / "cam0.mp4"), str(tmp_path / "cam1.mp4"), calib, log=None)
    with pytest.warns(UserWarning, match="stopped delivering frames after 3"):
        frames = list(src.frames())  # the "cameras" run dry: the stream ends
    assert len(frames) == 3 and src.delivered == 3 and src.dropped == 0
    assert np.abs(frames[1].right[8:-8, 8:-8].mean((0, 1)) - _pair(1)[1][0, 0, ::-1]).max() < 12


class Numbers:
    """A source of n tiny frames; raises at frame ``fail_at``; records the reading thread."""

    rig = subject = truth_joints_mm = truth_poses = None
    fps = 10.0

    def __init__(self, n, fail_at=None, delay=0.0):
        self.n, self.fail_at, self.delay = n, fail_at, delay
        self.threads = set()
        self.closed = False
        self.read = 0

    @property
    def num_frames(self):
        return self.n

    def frames(self, start=0, stop=None, step=1):
        stop = self.n if stop is None else min(stop, self.n)
        for i in range(start, stop, step):
            self.threads.add(threading.current_thread().name)
            if i == self.fail_at:
                raise ValueError(f"frame {i} is broken")
            time.sleep(self.delay)
            self.read += 1
            yield Frame(i, i / self.fps, np.full((2, 2, 3), i % 256, np.uint8), None)

    def close(self):
        self.closed = True


def test_read_ahead_keeps_order_and_reads_on_a_thread():
    src = Numbers(50)
    ra = ReadAhead(src, depth=4)
    got = [f.index for f in ra.frames(0, 50)]
    assert got == list(range(50))
    assert src.threads == {"torchmocap-readahead"}
    assert not ra.running and ra.num_frames == 50 and ra.fps == 10.0
    assert [f.index for f in ReadAhead(src).frames(3, 20, 5)] == [3, 8, 13, 18]
    ra.close()
    assert src.closed


def test_read_ahead_reraises_reader_errors_in_order():
    ra = ReadAhead(Numbers(10, fail_at=6), depth=3)
    seen = []
    with pytest.raises(ValueError, match="frame 6 is broken"):
        for f in ra.frames():
            seen.append(f.index)
    assert seen == [0, 1, 2, 3, 4, 5]
    assert not ra.running


def test_read_ahead_stops_cleanly_when_the_consumer_leaves_early():
    src = Numbers(1000, delay=0.001)
    ra = ReadAhead(src, depth=2)
    it = ra.frames()
    assert next(it).index == 0
    it.close()  # like a break out of the for loop
    assert not ra.running
    assert src.read < 10  # the thread stopped instead of reading everything
    with pytest.raises(ValueError):
        ReadAhead(src, depth=0)


def test_read_ahead_drop_oldest_counts_discards():
    src = Numbers(30)
    ra = ReadAhead(src, depth=2, drop_oldest=True)
    got = []
    for f in ra.frames():
        time.sleep(0.003)  # a slow consumer
        got.append(f.index)
    assert got == sorted(got) and got[-1] == 29
    assert ra.discarded == 30 - len(got)


def test_debug_maps_saved_every_nth_frame(tmp_path):
    class Two(Numbers):
        def frames(self, start=0, stop=None, step=1):
            for f in super().frames(start, stop, step):
                img = np.zeros((24, 32, 3), np.uint8)
                img[6:18, 8:24] = (30, 70, 200)  # a blue "shirt"
                yield Frame(f.index, f.time_s, img, img.copy())

    dm = DebugMaps(Two(5), tmp_path / "maps", every=2)
    assert len(list(dm.frames())) == 5
    names = sorted(p.name for p in (tmp_path / "maps").iterdir())
    assert names == [f"{i:06d}_{m}.png" for i in (0, 2, 4) for m in ("gradient", "shirt", "skin")]
    shirt = cv2.imread(str(tmp_path / "maps" / "000000_shirt.png"), cv2.IMREAD_GRAYSCALE)
    assert shirt.shape == (24, 2 * 32 + 2) and shirt[12, 16] == 255 and shirt[0, 0] == 0


def test_track_cli_side_by_side_with_debug_maps(tmp_path, calib, capsys):
    from torchmocap.track import main

    path = tmp_path / "sbs.mp4"
    wr = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 25.0, (2 * W, H))
    for i in range(3):
        wr.write(np.concatenate(_pair(i), axis=1))
    wr.release()
    out = tmp_path / "out"
    assert main(["--side-by-side", str(path), "--calib", str(calib), "--out", str(out), "--particles", "30",
                 "--debug-maps", "2", "--quiet", "--config", fixed_colours_config(tmp_path)]) == 0
    assert (out / "poses.csv").read_text().count("\n") == 1 + 3
    assert sorted(p.name for p in (out / "maps").iterdir())[:3] == ["000000_gradient.png", "000000_shirt.png",
                                                                     "000000_skin.png"]
    assert len(list((out / "maps").iterdir())) == 6  # frames 0 and 2
    capsys.readouterr()
    other = tmp_path / "other"  # a fresh OUT: the used one is refused before the options are checked
    assert main(["--side-by-side", str(path), "--out", str(other), "--quiet"]) == 2
    assert "--side-by-side needs --calib CALIB.yaml" in capsys.readouterr().err
    assert main([str(tmp_path / "seq"), "--live", "0", "1", "--calib", str(calib), "--out", str(other), "--quiet"]) == 2
    assert "give one input" in capsys.readouterr().err


def test_track_reads_a_folder_ahead_unless_told_not_to(tmp_path_factory, tmp_path, monkeypatch):
    """``track_sequence`` on a folder: frames decoded on the read-ahead thread
    (``compute.read_ahead_frames``), with 0 on the tracking thread; the same rows either way."""
    from conftest import tiny_scene
    from torchmocap.config import TrackConfig, replace_path
    from torchmocap.pipeline import track_sequence
    from torchmocap.sources import sequence

    readers = {}  # image file -> the threads that decoded it
    read = sequence._ImageFolders._read
    monkeypatch.setattr(sequence._ImageFolders, "_read", staticmethod(
        lambda path: readers.setdefault(path.name, set()).add(threading.current_thread().name) or read(path)))
    seq = tiny_scene(tmp_path_factory, "wave")
    rows = {}
    for depth in (3, 0):
        readers.clear()
        cfg = replace_path(replace_path(TrackConfig(), "filter.particles", 100), "compute.read_ahead_frames", depth)
        track_sequence(seq, tmp_path / f"run{depth}", cfg, max_frames=4, quiet=True)
        # frames 1-3 (frame 0 is also read by the colour check when the folder opens)
        threads = set().union(*(readers[f"{i:06d}.png"] for i in (1, 2, 3)))
        assert threads == ({"torchmocap-readahead"} if depth else {"MainThread"}), depth
        rows[depth] = (tmp_path / f"run{depth}" / "poses.csv").read_text()
    assert rows[3] == rows[0] and len(rows[0].splitlines()) == 5
