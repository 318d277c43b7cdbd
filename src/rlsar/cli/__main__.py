"""``python -m rlsar.cli``."""

from rlsar.cli import run

run()
