"""`python -m torchmocap.export`."""

import sys

from torchmocap.outputs.export import main

if __name__ == "__main__":
    sys.exit(main())
