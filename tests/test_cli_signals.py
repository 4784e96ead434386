"""SIGTERM and SIGHUP end a command as Ctrl-C does: no temporary file left, 128 + signal.

Names that are not UTF-8 are shown one way, ``\\xNN``, by every command and stream; the
out-of-memory line names only the command's own options.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import pytest

from rectify.errors import error_text, shown
from rectify.interrupts import Terminated

CLI = [sys.executable, "-m", "rectify"]
SAMPLES = Path(__file__).resolve().parents[1] / "samples"


def _wait_for(predicate, seconds: float = 60.0) -> bool:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.02)
    return False


@pytest.mark.parametrize("signum, code, name", [(signal.SIGTERM, 143, "SIGTERM"),
                                                (signal.SIGHUP, 129, "SIGHUP")])
def test_a_terminating_signal_while_writing_leaves_no_temporary_file(tmp_path, signum, code,
                                                                     name):
    """The signal is sent once the temporary output appears. On a loaded machine the
    write may still finish first: that run must have left the whole image and nothing
    else, and the test tries again (each outcome is checked; one must be the signal's)."""
    out = tmp_path / "x.png"
    for _ in range(5):
        proc = subprocess.Popen([*CLI, "warp", SAMPLES / "facade.jpg", SAMPLES / "facade.csv",
                                 "-o", out, "--size", "5000"],  # written for about 1.5 s
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            writing = _wait_for(lambda: any(p.name.startswith(".rectify-tmp.")
                                            for p in tmp_path.iterdir()))
            assert writing, "the warp never started writing its output"
            proc.send_signal(signum)
            _, err = proc.communicate(timeout=60)
        finally:
            proc.kill()
        assert proc.returncode in (0, code)
        if out.exists():  # the write won the race: the whole image, and nothing else
            assert [p.name for p in tmp_path.iterdir()] == ["x.png"]
            assert cv2.imread(str(out)).shape[1] == 5000
            out.unlink()
            continue
        assert proc.returncode == code
        assert err.strip().splitlines() == [f"error: terminated ({name})"]
        assert list(tmp_path.iterdir()) == []
        return
    pytest.fail("the signal never arrived while the output was being written")


def test_an_ignored_sighup_stays_ignored(tmp_path):
    # as under nohup: the hang-up does not end the command, which completes
    script = ("import signal, os, sys\n"
              "signal.signal(signal.SIGHUP, signal.SIG_IGN)\n"
              "from rectify.interrupts import raise_on_termination\n"
              "raise_on_termination()\n"
              "os.kill(os.getpid(), signal.SIGHUP)\n"
              "print(signal.getsignal(signal.SIGHUP) is signal.SIG_IGN)\n")
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                       timeout=60)
    assert (r.returncode, r.stdout.strip()) == (0, "True")


def test_terminated_carries_its_exit_code_through_pickling():
    import pickle

    exc = pickle.loads(pickle.dumps(Terminated(signal.SIGTERM)))
    assert (exc.signum, exc.exit_code, str(exc)) == (signal.SIGTERM, 143, "SIGTERM")
    assert isinstance(exc, KeyboardInterrupt)


def test_names_that_are_not_utf8_are_shown_as_bytes():
    name = os.fsdecode(b"caf\xe9.jpg")
    assert shown(name) == "caf\\xe9.jpg"
    assert shown(Path(name)) == "caf\\xe9.jpg"
    assert shown("caf\u00e9.jpg") == "caf\u00e9.jpg"  # valid UTF-8 is left alone
    assert error_text(FileNotFoundError(2, "No such file or directory", name)) == (
        "caf\\xe9.jpg: No such file or directory")


@pytest.mark.parametrize("command", ["warp", "solve", "verticals", "batch"])
def test_every_command_shows_a_name_that_is_not_utf8_the_same_way(tmp_path, command):
    bad = os.fsencode(tmp_path) + b"/nope\xe9.jpg"
    args = {
        "warp": [b"warp", bad, os.fsencode(SAMPLES / "facade.csv"), b"-o", b"o.png"],
        "solve": [b"solve", bad],
        "verticals": [b"verticals", bad, b"-o", b"o.png", b"--tilt", b"10"],
        "batch": [b"batch", bad, b"-o", os.fsencode(tmp_path / "out")],
    }[command]
    r = subprocess.run([os.fsencode(sys.executable), b"-m", b"rectify", *args],
                       capture_output=True, timeout=60, cwd=tmp_path)
    err = r.stderr.decode("ascii")  # nothing but ASCII escapes for the name
    assert r.returncode == 1, err
    assert len(err.splitlines()) == 1 and err.startswith("error: ")
    assert "nope\\xe9.jpg" in err and "\\udc" not in err


@pytest.mark.parametrize("command, hint", [
    ("solve", ""),
    ("warp", " (try a coarser --resolution, a smaller --size or --extent)"),
])
def test_out_of_memory_names_only_the_commands_own_options(tmp_path, runner, monkeypatch,
                                                           command, hint):
    """The allocation that fails is simulated (a real one would take the machine's
    memory); what is tested is the line the command prints for it."""
    from conftest import invoke

    import rectify.jobs
    import rectify.points

    def exhausted(*args, **kwargs):
        raise MemoryError

    monkeypatch.setattr(rectify.points, "read", exhausted)
    monkeypatch.setattr(rectify.jobs, "rectify_file", exhausted)
    args = {"solve": ["solve", SAMPLES / "facade.csv"],
            "warp": ["warp", SAMPLES / "facade.jpg", SAMPLES / "facade.csv", "-o",
                     tmp_path / "x.png"]}[command]
    r = invoke(runner, *args)
    assert r.exit_code == 1
    assert r.stderr.splitlines() == [f"error: not enough memory for this job{hint}"]


@pytest.mark.parametrize("module", ["typer", "rectify.cli.warp"])
def test_ctrl_c_while_the_command_starts_is_one_line(module):
    """A Ctrl-C during the command's own imports (typer's, or the command module's, which
    is imported when named) gives the one ``error: interrupted`` line and code 130."""
    script = ("import sys\n"
              "class CtrlC:\n"
              "    def find_spec(self, name, path=None, target=None):\n"
              f"        if name == {module!r}:\n"
              "            raise KeyboardInterrupt\n"
              "sys.meta_path.insert(0, CtrlC())\n"
              "from rectify.cli import main\n"
              "main()\n")
    r = subprocess.run([sys.executable, "-c", script, "warp", "--help"], capture_output=True,
                       text=True, timeout=60)
    assert (r.returncode, r.stderr, r.stdout) == (130, "error: interrupted\n", "")
