"""``python -m torchmocap.export`` as a program: an error raised below the command line (here in
``viz.plots``) is reported in one line with exit code 2, not as a traceback.

Run as ``python -m``, the command's module is ``__main__``; when the error class lived in that
module, the copy imported by ``viz.plots`` was a different class and escaped the ``except``.
"""
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent / "outputs"))
from test_export import make_run  # noqa: E402


def test_plots_error_is_one_line_and_exit_code_2(tmp_path):
    out = tmp_path / "run"
    make_run(out)
    missing = tmp_path / "no_such_sequence"
    proc = subprocess.run([sys.executable, "-m", "torchmocap.export", str(out), "--format", "plots",
                           "--truth", str(missing)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    assert proc.stderr.splitlines() == [f"error: {missing / 'truth' / 'poses.csv'}: no truth poses "
                                        "(SEQ/truth/poses.csv)"]
    assert not (out / "plots").exists() or not any((out / "plots").iterdir())
