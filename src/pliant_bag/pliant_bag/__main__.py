"""``python -m pliant_bag``: the bag commands (see :mod:`pliant_bag.cli`)."""

import sys

from pliant_bag.cli import main

sys.exit(main())
