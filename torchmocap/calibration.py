"""The old name of ``python -m torchmocap.calibrate stereo`` (stereo calibration -> ``calib.yaml``).

    python -m torchmocap.calibration BOARDS/ --pattern 9x6 --square-mm 25 --out calib.yaml

does what ``python -m torchmocap.calibrate stereo BOARDS/ ...`` does (same options), after a
one-line note on stderr. ``--k3`` is still accepted: k3 is now estimated by default
(``--fix-k3`` holds it at 0).
"""

from __future__ import annotations

import sys

from torchmocap.calibrate import main as calibrate_main

__all__ = ["main"]


def main(argv=None) -> int:
    """Forward ``argv`` to ``python -m torchmocap.calibrate stereo``; returns its exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    print("note: python -m torchmocap.calibration is the old name of python -m torchmocap.calibrate stereo",
          file=sys.stderr)
    return calibrate_main(["stereo", *argv])


if __name__ == "__main__":
    sys.exit(main())
