"""The typer app and its error handling.

Library errors (:class:`rectify.errors.RectifyError`) and OS errors become one
``error: …`` line on stderr and exit code 1; typer's usage errors keep exit code 2; a
traceback is shown only with ``--debug``. Commands import the library inside their
functions so that ``rectify --help`` starts fast (see :mod:`rectify.cli` for plain help).
"""

from __future__ import annotations

import typer
from typer.core import TyperGroup

from rectify import __version__
from rectify.errors import RectifyError

_state = {"debug": False}


class _Group(TyperGroup):
    """Turns library and OS errors into one ``error:`` line and exit code 1."""

    def invoke(self, ctx):
        try:
            return super().invoke(ctx)
        except (RectifyError, OSError) as exc:
            if _state["debug"]:
                raise
            typer.echo(f"error: {error_message(exc)}", err=True)
            ctx.exit(1)
        except KeyboardInterrupt:
            if _state["debug"]:
                raise
            typer.echo("error: interrupted", err=True)
            ctx.exit(130)


def error_message(exc: BaseException) -> str:
    """The one-line text of an error, naming the file for OS errors."""
    if isinstance(exc, OSError) and not isinstance(exc, RectifyError) and exc.filename:
        return f"{exc.filename}: {exc.strerror or exc}"
    return str(exc).splitlines()[0] if str(exc) else type(exc).__name__


app = typer.Typer(
    cls=_Group,
    name="rectify",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    context_settings={"help_option_names": ["-h", "--help"]},
)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"rectify {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    debug: bool = typer.Option(False, "--debug", help="Show a traceback on errors."),
    version: bool = typer.Option(
        False, "--version", callback=_version, is_eager=True, help="Print the version."
    ),
) -> None:
    """Photogrammetric rectification: façades and maps from control points,
    converging verticals, whole folders."""
    _state["debug"] = debug


def main(argv: list[str] | None = None) -> None:
    """Entry point of the console script and of ``python -m rectify``."""
    app(args=argv, prog_name="rectify")
