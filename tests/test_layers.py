"""The package's layers: every import, at module level or inside a function, points down.

maths (everything not named below) → jobs → batch → cli. The library never imports typer
or rich's console parts; only the command line does.
"""

import ast
from pathlib import Path

import pytest

import rectify

PACKAGE = Path(rectify.__file__).parent
TIERS = {"jobs": 1, "pipeline": 1, "batch": 2, "pick": 2, "cli": 3, "__main__": 3}
TIER_NAMES = ["maths", "jobs", "batch", "cli"]


def _module(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _tier(module: str) -> int:
    parts = module.split(".")
    return TIERS.get(parts[1], 0) if len(parts) > 1 else 0


def _imports(path: Path, source: str | None = None):
    """(line, imported module) for every import statement in the file."""
    package = _module(path) if path.name == "__init__.py" else _module(path).rpartition(".")[0]
    source = path.read_text(encoding="utf-8") if source is None else source
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module
            yield node.lineno, target
            for alias in node.names:  # `from rectify import jobs` imports rectify.jobs
                yield node.lineno, f"{target}.{alias.name}"


SOURCES = sorted(PACKAGE.rglob("*.py"))


def test_the_package_has_its_layers():
    modules = {_module(p) for p in SOURCES}
    assert {"rectify.jobs", "rectify.cli.app"} <= modules
    assert any(m.startswith("rectify.batch") for m in modules)


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: _module(p))
def test_imports_point_down(path):
    here = _tier(_module(path))
    wrong = []
    for line, target in _imports(path):
        if target.startswith("rectify.") and target.split(".")[1] in TIERS:
            there = _tier(target)
            if there > here:
                wrong.append(f"line {line}: {TIER_NAMES[here]} imports {target} "
                             f"({TIER_NAMES[there]})")
        if here < TIERS["cli"] and target.split(".")[0] in {"typer", "click"}:
            wrong.append(f"line {line}: the library imports {target}")
    assert not wrong, f"{_module(path)}: " + "; ".join(wrong)


def test_the_checker_sees_lazy_and_relative_imports():
    probe = PACKAGE / "ortho.py"
    src = ("def f():\n    from rectify.jobs import warp_file\n"
           "    from . import cli\n    from .batch import plan\n")
    found = {t for _, t in _imports(probe, src)}
    assert {"rectify.jobs", "rectify.cli", "rectify.batch"} <= found
    assert _tier("rectify.jobs") > _tier(_module(probe)) == 0
