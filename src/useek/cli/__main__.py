"""``python -m useek.cli``."""

from useek.cli import main

main()
