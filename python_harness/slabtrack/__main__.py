"""``python -m slabtrack``: the same as the ``slabtrack`` console script."""

import sys

from .cli import main

sys.exit(main())
