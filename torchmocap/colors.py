"""`python -m torchmocap.colors`."""

import sys

from torchmocap.imaging.colors import main

if __name__ == "__main__":
    sys.exit(main())
