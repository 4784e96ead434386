"""The ``rectify`` command line (the typer app ``rectify.cli.app.app``), one module per
command; importing this package imports neither typer nor a command."""

import sys


def main(argv: list[str] | None = None) -> None:
    """Entry point of the console script and of ``python -m rectify``."""
    try:
        from rectify.cli.app import main as run
    except KeyboardInterrupt:  # Ctrl-C while the command starts: one line, as at any later time
        sys.stderr.write("error: interrupted\n")
        raise SystemExit(130) from None
    run(argv)


__all__ = ["main"]
