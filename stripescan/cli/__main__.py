"""``python -m stripescan.cli``: the ``stripescan`` command."""

import sys

from stripescan.cli import main

sys.exit(main())
