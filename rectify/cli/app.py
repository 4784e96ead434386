"""The typer app and its error handling.

Every error is one line on stderr starting ``error:``: library errors
(:class:`rectify.errors.RectifyError`) and OS errors exit with code 1, usage errors
(bad options, typer's checks) with code 2, Ctrl-C with 130, SIGTERM and SIGHUP with 143
and 129 (:mod:`rectify.interrupts`: they unwind as Ctrl-C does, so no temporary file is
left), and anything unexpected is reported as an internal error (exit 1). Warnings of
numpy and OpenCV are not printed. A traceback and warnings are shown only with
``--debug``. Names that are not UTF-8 are printed as :func:`rectify.errors.shown` writes
them, on stdout and stderr alike. Commands import the library inside their functions so
that ``rectify --help`` starts fast (see :mod:`rectify.cli` for plain help).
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
from rectify.errors import RectifyError, error_text, shown
from rectify.interrupts import Terminated, raise_on_termination

_state = {"debug": False}

#: What ``error: not enough memory`` suggests, by command: only that command's options.
_MEMORY_HINTS = {
    "warp": " (try a coarser --resolution, a smaller --size or --extent)",
    "ortho": " (try a coarser --resolution, a smaller --size or --extent)",
    "verticals": " (try --crop, a smaller --aspect or a lower --max-pixels)",
    "batch": " (try fewer --workers)",
}


def _interrupted(exc: BaseException) -> tuple[str, int]:
    """The ``error:`` line and exit code of a Ctrl-C, SIGTERM or SIGHUP."""
    if isinstance(exc, Terminated):
        return f"error: terminated ({exc})", exc.exit_code
    return "error: interrupted", 130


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
            typer.echo(f"error: {shown(exc.format_message())}{hint}", err=True)
            sys.exit(exc.exit_code)
        except typer.Abort as exc:  # click's form of a KeyboardInterrupt while parsing
            if not standalone_mode:
                raise
            text, code = _interrupted(exc.__cause__ or exc.__context__ or exc)
            typer.echo(text, err=True)
            sys.exit(code)
        if standalone_mode:
            sys.exit(rv if isinstance(rv, int) else 0)
        return rv

    def invoke(self, ctx):
        debug = bool(ctx.params.get("debug")) or _state["debug"]  # parsed, not sys.argv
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
            except KeyboardInterrupt as exc:
                if _state["debug"]:
                    raise
                text, code = _interrupted(exc)
                typer.echo(text, err=True)
                ctx.exit(code)
            except MemoryError:
                if _state["debug"]:
                    raise
                hint = _MEMORY_HINTS.get(ctx.invoked_subcommand or "", "")
                typer.echo(f"error: not enough memory for this job{hint}", err=True)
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
    raise_on_termination()
    for stream in (sys.stdout, sys.stderr):
        if hasattr(stream, "reconfigure"):  # a name that is not UTF-8 never fails a print
            stream.reconfigure(errors="rectify.shown")
    app(args=argv, prog_name="rectify")
