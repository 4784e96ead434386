"""The shared option checks of the command line: malformed or out-of-range values are
usage errors (exit 2, one ``error:`` line naming the option, no file written) before any
work, for every command that takes them."""

from __future__ import annotations

import math

import pytest
import typer
from conftest import invoke

import rectify.cli.ortho  # noqa: F401  (registers the commands)
import rectify.cli.verticals  # noqa: F401
import rectify.cli.warp  # noqa: F401
from rectify.cli import options as opt


def usage_error(runner, tmp_path, args, option):
    before = set(tmp_path.iterdir())
    r = invoke(runner, *args)
    assert r.exit_code == 2, (args, r.exit_code, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), r.stderr
    assert option in lines[0], lines[0]
    assert "Traceback" not in r.stderr
    assert set(tmp_path.iterdir()) == before, "an output file appeared"
    return lines[0]


# the values refused, whatever the command that takes the option
SHARED = [
    (["--interp", "bicubic"], "--interp"),
    (["--background", "red"], "--background"),
    (["--background", "1,2"], "--background"),
    (["--background", "-1"], "--background"),
    (["--background", "nan"], "--background"),
    (["--background", "none"], "--background"),
    (["--background", "alpha"], "--background"),
    (["--background", "-0"], "--background"),
    (["--max-pixels", "0"], "--max-pixels"),
    (["--max-pixels", "-3"], "--max-pixels"),
    (["--max-pixels", "1e-9"], "--max-pixels"),
    (["--quality", "0"], "--quality"),
    (["--quality", "101"], "--quality"),
]
GRID = [
    (["--extent", "3,2,1,4"], "--extent"),
    (["--extent", "0,4,3,2"], "--extent"),
    (["--extent", "0,0,0,4"], "--extent"),
    (["--extent", "0,0,nan,4"], "--extent"),
    (["--extent", "0,0,inf,4"], "--extent"),
    (["--resolution", "0"], "--resolution"),
    (["--resolution", "-1"], "--resolution"),
    (["--resolution", "nan"], "--resolution"),
    (["--resolution", "inf"], "--resolution"),
    (["--size", "0"], "--size"),
    (["--size", "10x-1"], "--size"),
    (["--robust", "foo"], "--robust"),
]


@pytest.mark.parametrize(("args", "option"), SHARED + GRID)
def test_warp_refuses_bad_option_values(tmp_path, runner, good, args, option):
    img, pts, *_ = good
    usage_error(runner, tmp_path, ["warp", img, pts, "-o", tmp_path / "o.jpg", *args], option)


@pytest.mark.parametrize("value", ["none", "alpha"])
def test_an_ambiguous_background_says_what_to_use(tmp_path, runner, good, value):
    img, pts, *_ = good
    line = usage_error(runner, tmp_path, ["warp", img, pts, "-o", tmp_path / "o.png",
                                          "--background", value], "--background")
    assert f"'{value}' is ambiguous: use 'transparent' for an alpha channel" in line


def test_warp_usage_error_texts(tmp_path, runner, good):
    img, pts, *_ = good
    base = ["warp", img, pts, "-o", tmp_path / "o.png"]
    assert usage_error(runner, tmp_path, [*base, "--interp", "bicubic"], "--interp") \
        .startswith("error: Invalid value for --interp: expected one of nearest, linear, "
                    "cubic, lanczos, got 'bicubic'")
    assert "expected XMIN < XMAX and YMIN < YMAX, got '3,2,1,4'" in usage_error(
        runner, tmp_path, [*base, "--extent", "3,2,1,4"], "--extent")
    assert "expected a positive number, got 0" in usage_error(
        runner, tmp_path, [*base, "--resolution", "0"], "--resolution")
    assert "expected 'transparent', a value V or a colour R,G,B, got 'red'" in usage_error(
        runner, tmp_path, [*base, "--background", "red"], "--background")


@pytest.mark.parametrize(("args", "option"), SHARED + GRID)
def test_ortho_refuses_bad_option_values(tmp_path, runner, good, args, option):
    img, pts, *_ = good  # 2D points: the options are refused before the points are read
    usage_error(runner, tmp_path, ["ortho", img, pts, "-o", tmp_path / "o.jpg", "--plane",
                                   "y=0", *args], option)


@pytest.mark.parametrize(("args", "option"), SHARED)
def test_verticals_refuses_bad_shared_option_values(tmp_path, runner, good, args, option):
    img, *_ = good
    usage_error(runner, tmp_path, ["verticals", img, "-o", tmp_path / "o.jpg", "--tilt", "10",
                                   "--focal-px", "700", *args], option)


def test_the_parsers_convert_units():
    assert opt.radians("90") == pytest.approx(math.pi / 2) and opt.pan(" Auto ") == "auto"
    assert opt.pan("-45") == pytest.approx(-math.pi / 4)
    assert opt.megapixels("0.1") == 100_000 and opt.megapixels(1e-6) == 1
    assert opt.robust("ransac") == "ransac"


@pytest.mark.parametrize(("parse", "text"), [
    (opt.radians, "abc"), (opt.pan, "left"), (opt.megapixels, "0"), (opt.megapixels, "nan"),
    (opt.megapixels, "1e-9"), (opt.megapixels, "many"), (opt.robust, "foo"),
])
def test_parsers_raise_usage_errors(parse, text):
    with pytest.raises(typer.BadParameter, match=f"'?{text}'? is not|got '?{text}"):
        parse(text)


def test_a_library_option_error_names_the_commands_flag(tmp_path, runner, good, monkeypatch):
    from rectify.errors import OptionError

    def refuse(*args, **kwargs):
        raise OptionError(("max_pixels", "tile"), "too few")

    monkeypatch.setattr("rectify.jobs.rectify_file", refuse)
    img, pts, *_ = good
    line = usage_error(runner, tmp_path, ["warp", img, pts, "-o", tmp_path / "o.png"],
                       "--max-pixels")
    assert line == ("error: Invalid value for --max-pixels / tile: too few (see 'rectify warp "
                    "--help')")


def test_the_hosts_own_debug_flag_does_not_matter(tmp_path, monkeypatch, capsys):
    # a program that calls main() may have a --debug of its own in sys.argv
    from rectify.cli import main

    monkeypatch.setattr("sys.argv", ["host", "--debug"])
    with pytest.raises(SystemExit) as info:
        main(["solve", str(tmp_path / "nope.csv")])
    err = capsys.readouterr().err
    assert info.value.code == 1
    assert len(err.splitlines()) == 1 and err.startswith("error: ") and "Traceback" not in err


def test_a_debug_run_leaves_no_state_for_the_next(tmp_path, monkeypatch):
    # a host that called main(["--debug", ...]) once: the next call silences warnings again
    import warnings

    from rectify.cli import main
    from rectify.errors import InputError

    with pytest.raises(InputError):  # with --debug, the library's own exception
        main(["--debug", "solve", str(tmp_path / "nope.csv")])

    def noisy(path):
        warnings.warn("a warning of numpy", RuntimeWarning, stacklevel=2)
        raise InputError("bad points")

    monkeypatch.setattr("rectify.points.read", noisy)
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        with pytest.raises(SystemExit):
            main(["solve", str(tmp_path / "p.csv")])
    assert seen == []


def _clean_env() -> dict:
    import os

    return {k: v for k, v in os.environ.items() if not k.startswith("TYPER_")}


def test_importing_the_cli_leaves_the_environment_alone():
    import subprocess
    import sys

    code = "import os, rectify.cli; print(os.environ.get('TYPER_USE_RICH'))"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       env=_clean_env(), timeout=60)
    assert (r.returncode, r.stdout.strip()) == (0, "None"), r.stderr


def test_the_console_script_prints_plain_help():
    import subprocess
    import sys
    from pathlib import Path

    script = Path(sys.executable).with_name("rectify")
    r = subprocess.run([script, "warp", "--help"], capture_output=True, text=True,
                       env=_clean_env(), timeout=60)
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("Usage: rectify warp") and "--resolution" in r.stdout
    assert not set("╭─╮│") & set(r.stdout), "rich help boxes"


def test_a_mistyped_command_gets_a_suggestion():
    import subprocess
    import sys

    # in a new process: no command module is imported before the name is looked up
    r = subprocess.run([sys.executable, "-m", "rectify", "wrap"], capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 2
    assert r.stderr.strip() == "error: No such command 'wrap'. Did you mean 'warp'? (see " \
        "'rectify --help')"


def _index_rows():
    """(flags, commands) of each row of options.py's index of shared options; a row whose
    commands cell is empty continues the row above."""
    lines = opt.__doc__.splitlines()
    header = next(ln for ln in lines if ln.startswith("option ") and "commands" in ln)
    column = header.index("commands")
    body = lines[lines.index(header) + 2:]
    rows = []
    for line in body[:next(k for k, ln in enumerate(body) if ln.startswith("===="))]:
        flags = [f.strip() for f in line[:column].split(",") if f.strip()]
        commands = [c.strip() for c in line[column:].split(",") if c.strip()]
        if commands:
            rows.append((flags, commands))
        else:
            rows[-1][0].extend(flags)
    return rows


def test_the_option_index_says_which_command_has_which_option():
    """Each flag of the index is declared by every command it names, and every flag
    declared in options.py is in the index."""
    import click
    from typer.main import get_command

    from rectify.cli.app import app

    group = get_command(app)
    ctx = click.Context(group)
    indexed = set()
    for flags, commands in _index_rows():
        for flag in flags:
            name = flag.split(" ")[0]
            indexed.add(name.split("/")[0])
            for command in commands:
                params = group.get_command(ctx, command).params
                decls = {d for p in params for d in (*p.opts, p.name.upper())}
                assert name.split("/")[0] in decls, f"{command} has no {name}"
    declared = {d for v in vars(opt).values() for meta in getattr(v, "__metadata__", ())
                for d in (getattr(meta, "default", None), *(getattr(meta, "param_decls", None)
                                                           or ()))
                if isinstance(d, str) and d.startswith("--")}
    assert declared and declared <= indexed, declared - indexed
