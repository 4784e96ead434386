"""Every README command on samples/ runs as written, top to bottom, in a fresh folder."""

import re
import shlex
from pathlib import Path

from conftest import invoke

ROOT = Path(__file__).resolve().parent.parent


def readme_sample_commands() -> list[list[str]]:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    commands = []
    for block in re.findall(r"```sh\n(.*?)```", text, re.S):
        for line in block.replace("\\\n", " ").splitlines():
            words = shlex.split(line, comments=True)
            if words[:1] == ["rectify"] and any(w.startswith("samples/") for w in words):
                commands.append(words[1:])
    return commands


def test_the_readme_sample_commands_run_top_to_bottom(runner, tmp_path, monkeypatch):
    commands = readme_sample_commands()
    assert len(commands) >= 10, commands
    (tmp_path / "samples").symlink_to(ROOT / "samples")
    monkeypatch.chdir(tmp_path)
    for args in commands:
        r = invoke(runner, *args)
        assert r.exit_code == 0, (args, r.stderr)
