"""`python -m torchmocap.evaluate`."""

import sys

from torchmocap.evaluation.suite import main

if __name__ == "__main__":
    sys.exit(main())
