"""``python -m fmu_falsifier.cli``: the same as ``fmu-falsify``."""

import sys

from .main import main

if __name__ == "__main__":
    sys.exit(main())
