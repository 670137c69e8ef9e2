"""``python -m stripescan``: the ``stripescan`` command."""

from stripescan.cli import run_command

run_command()
