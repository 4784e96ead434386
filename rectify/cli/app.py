"""The typer app and its error handling: every error is one line on stderr, ``error: …``.

Exit codes: 2 for usage errors (typer's, and the library's :class:`~rectify.errors.OptionError`
shown with the command's flags); 1 for other library errors, OS errors, MemoryError and
defects; 130 after Ctrl-C, 143 and 129 after SIGTERM and SIGHUP (:mod:`rectify.interrupts`).
Only ``--debug`` shows tracebacks and warnings. Commands are imported when named, and
import the library inside their functions, so that start-up stays fast.
"""

import importlib
import sys
import warnings

import typer
from typer.core import TyperGroup
from typer.main import get_command_from_info

try:  # typer 0.28 vendors click
    from typer._click.exceptions import BadParameter, ClickException, NoArgsIsHelpError, UsageError
except ImportError:  # pragma: no cover - older typer uses click itself
    from click.exceptions import BadParameter, ClickException, NoArgsIsHelpError, UsageError

from rectify import __version__
from rectify.errors import OptionError, RectifyError, error_text, shown
from rectify.interrupts import Terminated, raise_on_termination

#: The commands, each in the module ``rectify.cli.<name>``.
COMMANDS = ("batch", "calibrate", "ortho", "pick", "solve", "verticals", "warp")

_GRID_HINT = " (try a coarser --resolution, a smaller --size or --extent)"
#: What ``error: not enough memory`` suggests, by command: only that command's options.
_MEMORY_HINTS = {"warp": _GRID_HINT, "ortho": _GRID_HINT, "batch": " (try fewer --workers)",
                 "verticals": " (try --crop, a smaller --aspect or a lower --max-pixels)"}


def _usage_line(message: str, command_path: str) -> str:
    return f"error: {shown(message)} (see '{command_path} --help')"


def _error(exc: BaseException, command=None, path: str = "rectify") -> tuple[str, int]:
    """The ``error:`` line and exit code of an exception raised by ``command``."""
    if isinstance(exc, OptionError):
        params = {p.name: p for p in (command.params if command else ())}
        flags = [max(params[n].opts, key=len) if n in params else n for n in exc.names]
        return _usage_line(f"Invalid value for {' / '.join(flags)}: {exc.reason}", path), 2
    if isinstance(exc, RectifyError | OSError):
        return f"error: {error_text(exc)}", 1
    if isinstance(exc, Terminated):
        return f"error: terminated ({exc})", exc.exit_code
    if isinstance(exc, KeyboardInterrupt):
        return "error: interrupted", 130
    if isinstance(exc, MemoryError):
        hint = _MEMORY_HINTS.get(command.name if command else "", "")
        return f"error: not enough memory for this job{hint}", 1
    return f"error: internal error: {error_text(exc)} (run with --debug for the traceback)", 1


class _Group(TyperGroup):
    """Loads commands when they are named; turns every error into one ``error:`` line."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.commands = {**dict.fromkeys(COMMANDS), **self.commands}  # None: not loaded yet

    def get_command(self, ctx, name: str):
        if name in COMMANDS and self.commands[name] is None:
            importlib.import_module(f"rectify.cli.{name}")
            info = next(c for c in app.registered_commands if c.name == name)
            self.commands[name] = get_command_from_info(
                info, pretty_exceptions_short=False, rich_markup_mode=None)
        return super().get_command(ctx, name)

    def main(self, *args, standalone_mode: bool = True, **kwargs):
        try:
            rv = super().main(*args, standalone_mode=False, **kwargs)
        except (ClickException, typer.Abort) as exc:
            if not standalone_mode:
                raise
            if type(exc) is BadParameter and exc.param_hint is None and \
                    getattr(exc.param, "param_type_name", "") == "option":
                exc.param_hint = max(exc.param.opts, key=len)  # --size, not '--size'
            if isinstance(exc, NoArgsIsHelpError):  # `rectify` alone: the help
                text, code = exc.format_message(), exc.exit_code
            elif isinstance(exc, typer.Abort):  # click's form of a Ctrl-C while parsing
                signal = [e for e in (exc.__cause__, exc.__context__) if isinstance(e, Terminated)]
                text, code = _error((signal or [KeyboardInterrupt()])[0])
            elif isinstance(exc, UsageError) and exc.ctx is not None:
                text, code = _usage_line(exc.format_message(), exc.ctx.command_path), 2
            else:
                text, code = f"error: {shown(exc.format_message())}", exc.exit_code
            typer.echo(text, err=True)
            sys.exit(code)
        if standalone_mode:
            sys.exit(rv if isinstance(rv, int) else 0)
        return rv

    def invoke(self, ctx):
        debug = bool(ctx.params.get("debug"))  # this call's flag, never the host's argv
        with warnings.catch_warnings():
            if not debug:
                warnings.simplefilter("ignore")
            try:
                return super().invoke(ctx)
            except (ClickException, typer.Exit, typer.Abort):
                raise
            except (Exception, KeyboardInterrupt) as exc:
                if debug:
                    raise
                name = ctx.invoked_subcommand
                command = self.get_command(ctx, name) if name else None
                text, code = _error(exc, command, f"{ctx.command_path} {name}")
                typer.echo(text, err=True)
                ctx.exit(code)


app = typer.Typer(
    cls=_Group,
    name="rectify",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,  # plain help: rich's would import rich on every --help
    context_settings={"help_option_names": ["-h", "--help"]},
)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"rectify {__version__}")
        raise typer.Exit()


@app.callback()
def _root(debug: bool = typer.Option(False, "--debug", help="Show a traceback on errors."),
          version: bool = typer.Option(False, "--version", callback=_version, is_eager=True,
                                       help="Print the version.")) -> None:
    """Photogrammetric rectification: façades and maps from control points,
    converging verticals, whole folders."""


def wrote(result) -> None:
    """The line a command prints for the image it wrote."""
    g = result.grid
    typer.echo(f"wrote {result.output} ({g.width} x {g.height} px, {g.res:.6g} units/px)",
               err=True)


def main(argv: list[str] | None = None) -> None:
    """Run the command line (``argv`` as after the program name; default ``sys.argv``)."""
    raise_on_termination()
    for stream in (sys.stdout, sys.stderr):
        if hasattr(stream, "reconfigure"):  # a name that is not UTF-8 never fails a print
            stream.reconfigure(errors="rectify.shown")
    app(args=argv, prog_name="rectify")
