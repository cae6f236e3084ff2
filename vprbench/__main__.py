"""``python -m vprbench``: the same command line as ``vprbench``."""

import sys

from vprbench.cli import main

sys.exit(main())
