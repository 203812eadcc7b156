"""The API reference (docs/api/*.md, rendered by mkdocs + mkdocstrings) covers the public API.

Every public module of `lie`, `splines` and `smoothing` (every module whose dotted name has
no part starting with ``_``) must be rendered by a ``::: module`` directive of a page under
docs/api/, and every name in every public ``__all__`` must be reachable there: rendered with
its module, rendered by its own directive, or (for the packages' top-level names) linked to
the module that renders it. So a new module or a new exported name without a place in the
reference fails here.

The docstrings' ``Arguments:`` sections are checked against the signatures (names grouped
as ``a, b:`` included): the site build tolerates grouped names, so this test is what keeps
a renamed or removed argument from lingering in the reference.

When mkdocs and mkdocstrings are installed (the ``[docs]`` extra), the site is built with
``mkdocs build --strict`` into a temporary directory and its object inventory must hold
every public module and name.
"""

from __future__ import annotations

import importlib
import importlib.util
import inspect
import pkgutil
import re
import subprocess
import sys
import zlib
from functools import cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
API_PAGES = ROOT / "docs" / "api"
PACKAGES = ("lie", "splines", "smoothing")
DIRECTIVE = re.compile(r"^::: (\S+)\n((?:[ ]{4}.*\n)*)", flags=re.M)
LINK = re.compile(r"\[`([\w.]+)`\]\[([\w.]+)\]")
ARG_SECTIONS = ("Arguments:", "Args:", "Parameters:")
ARG_ITEM = re.compile(r"(\*{0,2}\w+(?:, \*{0,2}\w+)*)(?: \([^)]*\))?:(?:\s|$)")


def _is_public(name: str) -> bool:
    return not any(part.startswith("_") for part in name.split("."))


@cache
def public_modules() -> tuple[str, ...]:
    """The dotted names of the packages and of all their public submodules."""
    names = []
    for package in PACKAGES:
        names.append(package)
        module = importlib.import_module(package)
        for info in pkgutil.walk_packages(module.__path__, prefix=package + "."):
            if _is_public(info.name):
                names.append(info.name)
    return tuple(names)


@cache
def directives() -> dict[str, str]:
    """``::: target`` directives of the reference pages: target -> its options block."""
    found: dict[str, str] = {}
    for page in sorted(API_PAGES.glob("*.md")):
        for target, options in DIRECTIVE.findall(page.read_text(encoding="utf-8")):
            found[target] = options
    return found


def _renders_members(target: str) -> bool:
    options = directives().get(target)
    return options is not None and "members:" not in options


def _exported(module_name: str) -> list[str]:
    return list(getattr(importlib.import_module(module_name), "__all__", ()))


def test_every_public_module_is_rendered():
    missing = [name for name in public_modules() if name not in directives()]
    assert not missing, f"public modules without a `::: module` line in docs/api/: {missing}"
    for package in PACKAGES:
        assert (API_PAGES / f"{package}.md").is_file()


def test_directives_name_public_objects():
    """A directive for a name that does not exist (a rename) fails here, not only in mkdocs."""
    wrong = []
    for target in directives():
        module_name, _, attr = target.rpartition(".")
        if target in public_modules():
            continue
        if module_name not in public_modules() or attr not in _exported(module_name):
            wrong.append(target)
    assert not wrong, f"directives naming no exported object: {wrong}"


def test_every_exported_name_is_in_the_reference():
    links: dict[str, set[str]] = {}
    for page in sorted(API_PAGES.glob("*.md")):
        for text, target in LINK.findall(page.read_text(encoding="utf-8")):
            links.setdefault(text, set()).add(target)
    missing = []
    for module_name in public_modules():
        module = importlib.import_module(module_name)
        for name in _exported(module_name):
            full = f"{module_name}.{name}"
            if _renders_members(module_name) or full in directives():
                continue
            obj = getattr(module, name)
            ok = False
            for target in links.get(full, ()):
                if target in directives() and getattr(obj, "__name__", None) == target:
                    ok = True  # a module, linked to its own page section
                home, _, attr = target.rpartition(".")
                if (
                    _renders_members(home)
                    and attr == name
                    and name in _exported(home)
                    and getattr(importlib.import_module(home), name) is obj
                ):
                    ok = True
            if not ok:
                missing.append(f"{full} (e.g. the row {_suggested_row(module_name, name, obj)})")
    assert not missing, "exported names not in docs/api/*.md:\n" + "\n".join(missing)


def _suggested_row(module_name: str, name: str, obj: object) -> str:
    """A row of a package page's "Top-level names" table that would place the name."""
    if inspect.ismodule(obj):
        return f"| [`{module_name}.{name}`][{obj.__name__}] | module |"
    for home in public_modules():
        if name in _exported(home) and getattr(importlib.import_module(home), name) is obj:
            if _renders_members(home):
                return f"| [`{module_name}.{name}`][{home}.{name}] | [`{home}`][{home}] |"
    return f"| [`{module_name}.{name}`][{module_name}.{name}] | below | and a `::: {module_name}.{name}`"


def _documented_arguments(doc: str) -> list[str]:
    """The names listed in a docstring's ``Arguments:`` sections (grouped names split)."""
    names: list[str] = []
    lines = doc.splitlines()
    for i, line in enumerate(lines):
        if line.strip() not in ARG_SECTIONS:
            continue
        indent = len(line) - len(line.lstrip())
        item_indent = None
        for item in lines[i + 1 :]:
            if not item.strip():
                continue
            depth = len(item) - len(item.lstrip())
            if depth <= indent:
                break
            if item_indent is None:
                item_indent = depth
            if depth == item_indent:
                match = ARG_ITEM.match(item.strip())
                if match:
                    names += [n.lstrip("*") for n in match.group(1).split(", ")]
    return names


def _callables():
    """(qualified name, object) for every public function, class and method."""
    seen = set()
    for module_name in public_modules():
        module = importlib.import_module(module_name)
        for name in _exported(module_name):
            obj = getattr(module, name)
            if inspect.ismodule(obj) or id(obj) in seen:
                continue
            seen.add(id(obj))
            if inspect.isclass(obj):
                yield f"{module_name}.{name}", obj
                for attr, member in vars(obj).items():
                    if attr.startswith("_"):
                        continue
                    func = getattr(member, "__func__", member)
                    if inspect.isfunction(func) and id(func) not in seen:
                        seen.add(id(func))
                        yield f"{module_name}.{name}.{attr}", func
            elif callable(obj):
                yield f"{module_name}.{name}", obj


def test_documented_arguments_are_in_the_signatures():
    wrong = []
    checked = 0
    for qualname, obj in _callables():
        documented = _documented_arguments(inspect.getdoc(obj) or "")
        if not documented:
            continue
        try:
            parameters = inspect.signature(obj).parameters
        except (TypeError, ValueError):
            continue
        if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in parameters.values()):
            continue  # the extra keywords are documented by name
        checked += 1
        unknown = [n for n in documented if n not in parameters]
        if unknown:
            wrong.append(f"{qualname}: {unknown}")
    assert checked > 100, checked  # the parser found the sections
    assert not wrong, "documented arguments missing from the signature:\n" + "\n".join(wrong)


def test_argument_parser_reads_grouped_names():
    doc = "Summary.\n\nArguments:\n    a, b: rotations.\n        More.\n    *rest: more.\n\nReturns:\n    x: no.\n"
    assert _documented_arguments(doc) == ["a", "b", "rest"]


def _inventory(path: Path) -> set[str]:
    data = path.read_bytes()
    start = 0
    for _ in range(4):  # the four header lines of a Sphinx v2 inventory
        start = data.index(b"\n", start) + 1
    body = zlib.decompress(data[start:]).decode("utf-8")
    return {line.split(" ", 1)[0] for line in body.splitlines() if line}


@pytest.mark.skipif(
    importlib.util.find_spec("mkdocs") is None
    or importlib.util.find_spec("mkdocstrings_handlers") is None,
    reason="mkdocs and mkdocstrings[python] are not installed (the [docs] extra)",
)
def test_reference_builds_strictly(tmp_path):
    site = tmp_path / "site"
    run = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(site)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert run.returncode == 0, run.stdout + run.stderr
    objects = _inventory(site / "objects.inv")
    missing = [m for m in public_modules() if m not in objects]
    for module_name in public_modules():
        missing += [
            f"{module_name}.{n}"
            for n in _exported(module_name)
            if f"{module_name}.{n}" not in objects
        ]
    assert not missing, f"not in the built reference: {missing}"
