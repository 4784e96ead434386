"""The ``rectify`` command line: one thin module per command over the library.

``rectify.cli.app`` holds the typer app and the error handling; importing this package
registers every command on it.
"""

from rectify.cli import batch, ortho, solve, verticals, warp  # noqa: F401  (register the commands)
from rectify.cli.app import app, main

__all__ = ["app", "main"]
