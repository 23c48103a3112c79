"""``python -m useek.cli``."""

from useek.cli import app

app()
