"""``python -m fmu_falsifier.cli``: the same as ``fmu-falsify``."""

import sys

from .main import main

sys.exit(main())
