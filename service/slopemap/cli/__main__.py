"""``python -m slopemap.cli``: the same as the ``slopemap`` command."""

import sys

from slopemap.cli import main

sys.exit(main())
