"""The ``rectify`` command line: one thin module per command over the library.

``rectify.cli.app`` holds the typer app and the error handling; importing this package
registers every command on it.

Help is plain text unless ``TYPER_USE_RICH=1`` is set: typer's rich help imports rich's
Markdown and traceback modules, about 130 ms on every ``--help``. Tables and progress
bars use rich directly.
"""

import os
import sys

os.environ.setdefault("TYPER_USE_RICH", "0")  # read by typer when it is first imported

try:
    from rectify.cli import batch, ortho, solve, verticals, warp  # noqa: F401  (register)
    from rectify.cli.app import app, main
except KeyboardInterrupt:  # Ctrl-C while the command starts: one line, as at any later time
    sys.stderr.write("error: interrupted\n")
    raise SystemExit(130) from None

__all__ = ["app", "main"]
