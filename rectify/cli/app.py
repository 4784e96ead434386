"""The typer app and its error handling.

Every error is one line on stderr starting ``error:``: library errors
(:class:`rectify.errors.RectifyError`) and OS errors exit with code 1, usage errors
(bad options, typer's checks) with code 2, Ctrl-C with 130, and anything unexpected is
reported as an internal error (exit 1). Warnings of numpy and OpenCV are not printed. A
traceback and warnings are shown only with ``--debug``. Commands import the library
inside their functions so that ``rectify --help`` starts fast (see :mod:`rectify.cli`
for plain help).
"""

from __future__ import annotations

import sys
import warnings

import typer
from typer.core import TyperGroup

try:  # typer 0.28 vendors click
    from typer._click.exceptions import ClickException, NoArgsIsHelpError, UsageError
except ImportError:  # pragma: no cover - older typer uses click itself
    from click.exceptions import ClickException, NoArgsIsHelpError, UsageError

from rectify import __version__
from rectify.errors import RectifyError, error_text

_state = {"debug": False}


class _Group(TyperGroup):
    """Turns every error into one ``error:`` line and its exit code."""

    def main(self, *args, standalone_mode: bool = True, **kwargs):
        try:
            rv = super().main(*args, standalone_mode=False, **kwargs)
        except NoArgsIsHelpError as exc:  # `rectify` alone: the help, as click shows it
            if not standalone_mode:
                raise
            typer.echo(exc.format_message(), err=True)
            sys.exit(exc.exit_code)
        except ClickException as exc:  # usage errors: exit code 2
            if not standalone_mode:
                raise
            hint = ""
            if isinstance(exc, UsageError) and exc.ctx is not None:
                hint = f" (see '{exc.ctx.command_path} --help')"
            typer.echo(f"error: {exc.format_message()}{hint}", err=True)
            sys.exit(exc.exit_code)
        except typer.Abort:
            if not standalone_mode:
                raise
            typer.echo("error: interrupted", err=True)
            sys.exit(130)
        if standalone_mode:
            sys.exit(rv if isinstance(rv, int) else 0)
        return rv

    def invoke(self, ctx):
        debug = "--debug" in sys.argv[1:] or _state["debug"]
        with warnings.catch_warnings():
            if not debug:
                warnings.simplefilter("ignore")
            try:
                return super().invoke(ctx)
            except (ClickException, typer.Exit, typer.Abort):
                raise
            except (RectifyError, OSError) as exc:
                if _state["debug"]:
                    raise
                typer.echo(f"error: {error_text(exc)}", err=True)
                ctx.exit(1)
            except KeyboardInterrupt:
                if _state["debug"]:
                    raise
                typer.echo("error: interrupted", err=True)
                ctx.exit(130)
            except MemoryError:
                if _state["debug"]:
                    raise
                typer.echo("error: not enough memory for this job (try a coarser --resolution "
                           "or a smaller --extent)", err=True)
                ctx.exit(1)
            except Exception as exc:  # a defect of rectify: still one line, no traceback
                if _state["debug"]:
                    raise
                typer.echo(f"error: internal error: {error_text(exc)} (run with --debug for "
                           "the traceback)", err=True)
                ctx.exit(1)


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
