"""``python -m stripescan``: the ``stripescan`` command."""

import sys

from stripescan.cli import main

sys.exit(main())
