"""Every number of every command is checked by argparse, and every user error is one ``error:``
line with exit code 2 and no traceback (issue cases: ``--threads -1``, ``--max-frames -3``,
``--debug-maps 0``, ``--particles 10000000``)."""

import importlib

import pytest

from conftest import tiny_scene

SEQ = "SEQ"  # replaced by the tiny scene
USAGE_CASES = [
    ("track", [SEQ, "--threads", "-1"], "--threads"),
    ("track", [SEQ, "--max-frames", "-3"], "--max-frames"),
    ("track", [SEQ, "--max-frames", "0"], "--max-frames"),
    ("track", [SEQ, "--debug-maps", "0"], "--debug-maps"),
    ("track", [SEQ, "--particles", "0"], "--particles"),
    ("track", [SEQ, "--particles", "1e3"], "--particles"),
    ("track", [SEQ, "--seed", "-1"], "--seed"),
    ("track", ["--live", "0", "-1", "--calib", "calib.yaml"], "--live"),
    ("evaluate", [SEQ, "--out", "o", "--runs", "0"], "--runs"),
    ("evaluate", [SEQ, "--out", "o", "--max-frames", "-3"], "--max-frames"),
    ("evaluate", [SEQ, "--out", "o", "--max-batch", "0"], "--max-batch"),
    ("evaluate", [SEQ, "--out", "o", "--threads", "-1"], "--threads"),
    ("evaluate", [SEQ, "--out", "o", "--particles", "-5"], "--particles"),
    ("colors", [SEQ, "--frame", "-1"], "--frame"),
    ("colors", [SEQ, "--shirt-box", "0", "0", "-5", "10"], "--shirt-box"),
    ("export", ["OUT", "--format", "bvh", "--fps", "0"], "--fps"),
]


def _argv(argv, seq):
    return [str(seq) if a == SEQ else a for a in argv]


def _one_error_line(err: str) -> str:
    assert "Traceback" not in err
    lines = [line for line in err.splitlines() if "error:" in line]
    assert len(lines) == 1, err
    return lines[0]


@pytest.mark.parametrize("command, argv, option", USAGE_CASES,
                         ids=[f"{c}{' '.join(a[1:] if a[0] == SEQ else a)}" for c, a, _ in USAGE_CASES])
def test_bad_numbers_are_usage_errors(command, argv, option, tmp_path_factory, capsys):
    main = importlib.import_module(f"torchmocap.{command}").main
    with pytest.raises(SystemExit) as exc:
        main(_argv(argv, tiny_scene(tmp_path_factory, "wave")))
    assert exc.value.code == 2
    line = _one_error_line(capsys.readouterr().err)
    assert f"argument {option}" in line


def test_too_many_particles_is_one_error_with_the_largest_count(tmp_path_factory, tmp_path, capsys):
    from torchmocap.track import main

    # 10**9 particles need terabytes on any machine (10**7 fits where more than ~60 GB are free)
    out = tmp_path / "out"
    assert main([str(tiny_scene(tmp_path_factory, "wave")), "--out", str(out), "--particles", "1000000000",
                 "--quiet"]) == 2
    line = _one_error_line(capsys.readouterr().err)
    assert line.startswith("error: filter.particles = 1000000000 needs about") and "at most" in line
    largest = int(line.split("at most ")[1].split()[0])
    assert 1000 < largest < 10**9
    assert not out.exists() or not any(out.iterdir())  # refused before anything is written


@pytest.mark.parametrize("command, argv", [
    ("track", ["NO_SUCH_SEQ", "--out", "o"]),
    ("evaluate", ["NO_SUCH_SEQ", "--out", "o"]),
    ("evaluate", [SEQ, "--out", "SEQ_TRUTH"]),
    ("colors", ["NO_SUCH_SEQ"]),
])
def test_input_errors_are_one_line(command, argv, tmp_path_factory, tmp_path, capsys, monkeypatch):
    seq = tiny_scene(tmp_path_factory, "wave")
    monkeypatch.chdir(tmp_path)
    argv = [str(seq / "truth") if a == "SEQ_TRUTH" else a for a in _argv(argv, seq)]
    main = importlib.import_module(f"torchmocap.{command}").main
    assert main(argv) == 2
    assert _one_error_line(capsys.readouterr().err).startswith("error: ")
