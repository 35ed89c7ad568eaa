"""`python -m biartic`: the same entry point as the `biartic` console script."""

import sys

from biartic.cli import main

sys.exit(main())
