"""Fuzzed inputs: calib.yaml, subject.yaml, configuration files and frame folders, mutated as a
careless or hostile user would (keys deleted, wrong types, NaN / inf, huge and negative numbers,
truncated files, binary junk, empty files, images of another size, renamed files).

Each case must end in one clear error (an instance of the area's user-error class, whose
message names the file or folder) or in a valid open, never in any other exception. A handful
of cases go through ``python -m torchmocap.track`` on 2-3 frames: exit 0, or exit 2 with one
``error:`` line. Examples are derandomised (the same cases every run) and the whole file runs
in about 20 s on one core.
"""
import contextlib
import shutil
import tempfile
import typing
import warnings
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from conftest import fixed_colours_config
from torchmocap.body import SubjectError, SubjectMeasurements, load_subject
from torchmocap.geometry import CalibrationError, StereoRig, load_calib, save_calib
from torchmocap.schema import dataclass_from_dict
from torchmocap.sources import SequenceError, open_sequence
from torchmocap.tracking.config import ConfigError, TrackConfig, config_to_dict, load_config

FUZZ = dict(derandomize=True, database=None, deadline=None, print_blob=True,
            suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
W, H = 64, 48

# -- values and file-level damage ------------------------------------------------------------

EDGE_VALUES = [None, True, "", "abc", "1e3", [], {}, [1, 2], {"a": 1}, 0, -1, -1e9, 1e308, 10 ** 400,
               float("nan"), float("inf"), float("-inf"), 0.001, 2 ** 63, -2 ** 63 - 1]
"""Values tried at every key (the sweeps below) and drawn by the fuzzers."""
JUNK_VALUES = st.one_of(
    st.sampled_from(EDGE_VALUES),
    st.integers(min_value=-10 ** 12, max_value=10 ** 12),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=8),
)


def _damage(data: bytes, draw) -> bytes:
    """One file-level mutation: truncated, bytes flipped, junk inserted, emptied, replaced by junk."""
    # half the cases keep the file whole, so that the mutated values reach the checks of meaning
    kind = draw(st.sampled_from(["keep"] * 5 + ["truncate", "flip", "insert", "empty", "junk"]))
    if kind == "truncate":
        return data[:draw(st.integers(0, max(0, len(data) - 1)))]
    if kind == "flip":
        b = bytearray(data)
        for _ in range(draw(st.integers(1, 8))):
            if b:
                b[draw(st.integers(0, len(b) - 1))] = draw(st.integers(0, 255))
        return bytes(b)
    if kind == "insert":
        i = draw(st.integers(0, len(data)))
        return data[:i] + draw(st.binary(min_size=1, max_size=16)) + data[i:]
    if kind == "empty":
        return b""
    if kind == "junk":
        return draw(st.binary(max_size=300))
    return data


def _mutate_mapping(d: dict, draw, paths: list[tuple]) -> None:
    """Delete, retype or add keys of a (nested) mapping in place; ``paths`` are the key paths."""
    for _ in range(draw(st.integers(1, 3))):
        path = draw(st.sampled_from(paths))
        parent = d
        for k in path[:-1]:
            parent = parent.get(k) if isinstance(parent, dict) else None
            if not isinstance(parent, dict):
                break
        else:
            action = draw(st.sampled_from(["delete", "value", "unknown"]))
            if action == "delete":
                parent.pop(path[-1], None)
            elif action == "value":
                parent[path[-1]] = draw(JUNK_VALUES)
            else:
                parent[draw(st.text(min_size=1, max_size=6))] = draw(JUNK_VALUES)


def _expect_clear(call, errors, names: str):
    """Run ``call``: success, or an ``errors`` instance whose message names ``names``."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            return call()
        except errors as exc:
            assert names in str(exc), f"the message does not name {names}: {exc}"
            assert "\n" not in str(exc).strip(), f"not one line: {exc!r}"
            return None


@contextlib.contextmanager
def _tmp():
    d = tempfile.mkdtemp(prefix="torchmocap-fuzz-")
    try:
        yield Path(d)
    finally:
        shutil.rmtree(d, ignore_errors=True)


# -- calib.yaml -------------------------------------------------------------------------------

def _calib_entries() -> dict:
    K = np.array([[390.0 * W / 320, 0, (W - 1) / 2], [0, 390.0 * W / 320, (H - 1) / 2], [0, 0, 1]])
    return dict(image_width=W, image_height=H, K1=K, D1=np.zeros((1, 5)), K2=K.copy(), D2=np.zeros((1, 5)),
                R=np.eye(3), T=np.array([[-110.0], [0.0], [0.0]]))


CALIB_VALUES = st.one_of(
    JUNK_VALUES.filter(lambda v: isinstance(v, (int, float, str)) and not isinstance(v, bool)
                       and not (isinstance(v, int) and abs(v) >= 2 ** 31)),
    st.sampled_from([np.zeros((3, 3)), np.full((3, 3), np.nan), np.full((3, 1), np.inf), np.ones((2, 2)),
                     -np.eye(3), 1e300 * np.eye(3), np.zeros((1, 8)), np.array([[0.1]])]),
)


@settings(**FUZZ, max_examples=100)
@given(st.data())
def test_fuzzed_calib_yaml(data):
    entries = _calib_entries()
    for _ in range(data.draw(st.integers(0, 3))):
        key = data.draw(st.sampled_from(sorted(entries)))
        action = data.draw(st.sampled_from(["scale", "element", "delete", "junk"]))
        if action == "delete":
            entries.pop(key, None)
        elif action == "junk":
            entries[key] = data.draw(CALIB_VALUES)
        elif isinstance(entries.get(key), np.ndarray):
            value = np.array(entries[key], dtype=np.float64)
            if action == "scale":  # units: metres, cm, another resolution, a sign
                value *= data.draw(st.sampled_from([0.001, 0.01, 0.5, 2.0, 100.0, 1000.0, -1.0]))
            else:
                flat = value.reshape(-1)
                flat[data.draw(st.integers(0, flat.size - 1))] += data.draw(st.floats(-1e4, 1e4))
            entries[key] = value
    with _tmp() as d:
        path = d / "calib.yaml"
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
        for k, v in entries.items():
            fs.write(k, v)
        fs.release()
        path.write_bytes(_damage(path.read_bytes(), data.draw))
        rig = _expect_clear(lambda: load_calib(path), CalibrationError, str(path))
        if rig is not None:
            assert rig.width > 0 and np.isfinite(rig.T_mm.numpy()).all()


# -- subject.yaml -----------------------------------------------------------------------------

@settings(**FUZZ, max_examples=100)
@given(st.data())
def test_fuzzed_subject_yaml(data):
    values = SubjectMeasurements().to_dict()
    if data.draw(st.booleans()):
        scale = data.draw(st.sampled_from([0.001, 0.1, 1.0, 25.4, 1000.0]))  # metres, cm, inches, ...
        values = {k: v * scale for k, v in values.items()}
    _mutate_mapping(values, data.draw, [(k,) for k in values])
    with _tmp() as d:
        path = d / "subject.yaml"
        path.write_bytes(_damage(yaml.safe_dump(values).encode(), data.draw))
        s = _expect_clear(lambda: load_subject(path), SubjectError, str(path))
        if s is not None:
            assert all(np.isfinite(v) and v > 0 for v in s.to_dict().values())


# -- configuration files ----------------------------------------------------------------------

def _key_paths(d: dict, prefix=()) -> list[tuple]:
    out = []
    for k, v in d.items():
        out.append(prefix + (k,))
        if isinstance(v, dict):
            out += _key_paths(v, prefix + (k,))
    return out


CONFIG = config_to_dict(TrackConfig())
CONFIG_PATHS = _key_paths(CONFIG)


@settings(**FUZZ, max_examples=60)
@given(st.data())
def test_fuzzed_config_yaml(data):
    cfg = yaml.safe_load(yaml.safe_dump(CONFIG))  # a deep copy
    _mutate_mapping(cfg, data.draw, CONFIG_PATHS)
    with _tmp() as d:
        path = d / "preset.yaml"
        path.write_bytes(_damage(yaml.safe_dump(cfg).encode(), data.draw))
        out = _expect_clear(lambda: load_config(path), ConfigError, str(path))
        assert out is None or isinstance(out, TrackConfig)


def test_every_subject_and_config_key_with_every_edge_value(tmp_path):
    """A sweep, not a sample: each key of subject.yaml and of the configuration, each edge value."""
    path = tmp_path / "subject.yaml"
    for key in SubjectMeasurements().to_dict():
        for value in EDGE_VALUES:
            path.write_text(yaml.safe_dump({key: value}))
            _expect_clear(lambda: load_subject(path), SubjectError, str(path))
    hints = typing.get_type_hints(TrackConfig)
    for dotted in CONFIG_PATHS:
        # each section's dataclass alone (building the whole TrackConfig 2000 times takes 10 s)
        cls, data = (hints[dotted[0]], {}) if len(dotted) > 1 else (TrackConfig, {})
        parent = data
        for k in dotted[1:-1] if len(dotted) > 1 else ():
            parent = parent.setdefault(k, {})
        for value in EDGE_VALUES:
            parent[dotted[-1]] = value
            out = _expect_clear(lambda: dataclass_from_dict(cls, data, "preset.yaml"), ConfigError, "preset.yaml")
            assert out is None or isinstance(out, cls)


def test_every_calib_key_with_every_edge_value(tmp_path):
    path = tmp_path / "calib.yaml"
    values = [v for v in EDGE_VALUES if isinstance(v, (int, float, str)) and not isinstance(v, bool)
              and not (isinstance(v, int) and abs(v) >= 2 ** 31)]
    values += [np.full((3, 3), np.nan), np.zeros((3, 3)), np.ones((3, 1)) * 1e300, np.zeros((0, 0))]
    for key in _calib_entries():
        for value in values:
            fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
            for k, v in {**_calib_entries(), key: value}.items():
                fs.write(k, v)
            fs.release()
            _expect_clear(lambda: load_calib(path), CalibrationError, str(path))


# -- frame folders ----------------------------------------------------------------------------

N_FRAMES = 3


def _scene(root: Path) -> Path:
    """A small colour sequence: calib.yaml, subject.yaml, meta.yaml, left/ and right/ (3 PNGs)."""
    root.mkdir(parents=True)
    save_calib(StereoRig.paper_default(W, H), root / "calib.yaml")
    (root / "meta.yaml").write_text("fps: 25\n")
    (root / "subject.yaml").write_text("shoulder_width: 370\n")
    rng = np.random.default_rng(0)
    for side in ("left", "right"):
        (root / side).mkdir()
        for i in range(N_FRAMES):
            img = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
            img[10:30, 20:40] = (200, 60, 30)  # a blue patch (BGR)
            cv2.imwrite(str(root / side / f"{i:06d}.png"), img)
    return root


def _mutate_folder(root: Path, draw) -> None:
    files = sorted(p for p in root.rglob("*") if p.is_file())
    for _ in range(draw(st.integers(1, 2))):
        files = sorted(p for p in root.rglob("*") if p.is_file())
        if not files:
            return
        target = draw(st.sampled_from(files))
        action = draw(st.sampled_from(["delete", "damage", "resize", "grey", "rename_no_number",
                                       "rename_number", "rename_suffix", "deep", "remove_folder"]))
        if action == "delete":
            target.unlink()
        elif action == "damage":
            target.write_bytes(_damage(target.read_bytes(), draw))
        elif action in ("resize", "grey", "deep") and target.suffix == ".png":
            img = cv2.imread(str(target))
            if img is None:
                continue
            if action == "resize":
                img = cv2.resize(img, (W + draw(st.integers(-8, 8)) or W + 1, H + draw(st.integers(1, 8))))
            elif action == "grey":
                img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
            else:
                img = img.astype(np.uint16) * 257  # 16-bit
            suffix = draw(st.sampled_from([".png", ".jpg", ".bmp"]))
            target.unlink()
            cv2.imwrite(str(target.with_suffix(suffix)), img)
        elif action == "rename_no_number":
            target.rename(target.with_name("frame" + target.suffix))
        elif action == "rename_number":
            target.rename(target.with_name(f"{draw(st.integers(0, 12))}{target.suffix}"))
        elif action == "rename_suffix":
            target.rename(target.with_suffix(draw(st.sampled_from([".txt", ".PNG", ".jpeg", ""]))))
        elif action == "remove_folder" and target.parent != root:
            shutil.rmtree(target.parent)


def _open_and_read(root: Path, allow_gaps: bool):
    seq = open_sequence(root, allow_gaps=allow_gaps)
    with seq:
        for f in seq:
            if not f.missing:
                assert f.left.shape == (H, W, 3) and f.right.shape == (H, W, 3) and f.left.dtype == np.uint8
            else:
                assert f.left is None and f.right is None
    return seq


@settings(**FUZZ, max_examples=60)
@given(st.data(), st.booleans())
def test_fuzzed_frame_folders(data, allow_gaps):
    with _tmp() as d:
        root = _scene(d / "seq")
        _mutate_folder(root, data.draw)
        _expect_clear(lambda: _open_and_read(root, allow_gaps), SequenceError, str(root))


TRACK_CASES = [  # (what, mutation): a handful of end-to-end runs
    ("intact", lambda root: None),
    ("corrupt right frame", lambda root: (root / "right" / "000001.png").write_bytes(b"\x89PNG\r\n\x1a\njunk")),
    ("subject in metres", lambda root: (root / "subject.yaml").write_text("shoulder_width: 0.37\n")),
    ("calib T in metres", lambda root: save_calib(StereoRig.paper_default(W, H, baseline_mm=0.11),
                                                  root / "calib.yaml")),
    ("binary meta.yaml", lambda root: (root / "meta.yaml").write_bytes(b"\x00\xff\xfe junk")),
]


@pytest.mark.parametrize("what, mutate", TRACK_CASES, ids=[c[0] for c in TRACK_CASES])
def test_track_cli_on_damaged_folders(tmp_path, capsys, what, mutate):
    from torchmocap.track import main

    root = _scene(tmp_path / "seq")
    mutate(root)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        code = main([str(root), "--out", str(tmp_path / "out"), "--particles", "20", "--quiet",
                     "--config", fixed_colours_config(tmp_path)])  # nobody in the frames: no colour search
    err = capsys.readouterr().err
    assert "Traceback" not in err
    if what in ("intact", "corrupt right frame"):
        assert code == 0
        assert (tmp_path / "out" / "poses.csv").read_text().count("\n") == 1 + N_FRAMES
        rows = (tmp_path / "out" / "joints.csv").read_text().splitlines()[1:]
        missing = {r.split(",")[0] for r in rows if r.endswith(",missing")}
        assert missing == ({"1"} if what == "corrupt right frame" else set())
    else:
        assert code == 2 and err.startswith("error: ") and str(root) in err and err.count("\n") == 1
