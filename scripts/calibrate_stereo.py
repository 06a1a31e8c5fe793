"""Stereo calibration from chessboard image pairs -> calib.yaml (docs/formats.md §8).

    python scripts/calibrate_stereo.py BOARDS/ --pattern 9x6 --square-mm 25 --out calib.yaml
    python scripts/calibrate_stereo.py 'shots/left_*.png' 'shots/right_*.png' --square-mm 25

BOARDS/ holds left/ and right/ with one image of each pair under the same name (or in the same
sorted order). Prints the RMS reprojection error and the pairs where the board was not found.
The same as ``python -m torchmocap.calibration``; the work is done by
:mod:`torchmocap.geometry.calibration`.
"""

import sys

from torchmocap.calibration import main

if __name__ == "__main__":
    sys.exit(main())
