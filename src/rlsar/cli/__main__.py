"""``python -m rlsar.cli``."""

import sys

from rlsar.cli import main

sys.exit(main())
