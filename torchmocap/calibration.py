"""`python -m torchmocap.calibration`."""

import sys

from torchmocap.geometry.calibration import main

if __name__ == "__main__":
    sys.exit(main())
