"""Stereo calibration from chessboard image pairs -> calib.yaml (docs/formats.md §8).

    python scripts/calibrate_stereo.py BOARDS/ --pattern 9x6 --square-mm 25 --out calib.yaml
    python scripts/calibrate_stereo.py 'shots/left_*.png' 'shots/right_*.png' --square-mm 25

The same as ``python -m torchmocap.calibrate stereo`` (every option of it); the work is done by
:mod:`torchmocap.geometry.calibration`.
"""

import sys

from torchmocap.calibrate import main

if __name__ == "__main__":
    sys.exit(main(["stereo", *sys.argv[1:]]))
