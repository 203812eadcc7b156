"""What `pip install .` gives: the installed commands resolve, every subpackage is shipped
(the commands' behaviour and `--help` are tested in tests/test_commands.py)."""

import importlib
from fnmatch import fnmatch
from pathlib import Path

import tomllib

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))


def test_commands_resolve_to_callables():
    scripts = PYPROJECT["project"]["scripts"]
    assert {"lietraj-evaluate", "lietraj-smooth"} <= set(scripts)
    for name, target in scripts.items():
        module, _, attr = target.partition(":")
        assert callable(getattr(importlib.import_module(module), attr)), name


def test_every_subpackage_is_shipped():
    include = PYPROJECT["tool"]["setuptools"]["packages"]["find"]["include"]
    packages = [
        ".".join(p.parent.relative_to(ROOT).parts)
        for top in ("lie", "splines", "smoothing")
        for p in (ROOT / top).rglob("__init__.py")
    ]
    assert {"lie", "lie.testing", "lie.commands", "splines", "smoothing"} <= set(packages)
    for package in packages:
        assert any(fnmatch(package, pattern) for pattern in include), package
