"""Architecture rules, checked on the source of lie/, splines/ and smoothing/.

- Packages use each other only through public names: no ``from lie._x import …``,
  ``from lie import _x``, ``import lie._x`` or ``<name bound to lie>._x`` in splines or
  smoothing (and likewise between any two of the three packages).
- ``optimization_barrier`` and ``platform_dependent`` appear only in lie/_numerics.py.
- lie never imports splines or smoothing (not even lazily inside a function), and the
  modules of lie import each other without a circle.
- Every public module has ``__all__``; every name in it exists and has a docstring.
"""

import ast
import importlib
import inspect
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("lie", "splines", "smoothing")


def _sources():
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            yield package, path


def _module_name(path):
    rel = path.relative_to(ROOT).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


def _private(name):
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def cross_package_private_uses(source, package, filename="<source>"):
    """(line, text) for every use of another package's private name in `source`.

    `package` is the package the source belongs to. Checked: ``from Q._m import …``,
    ``from Q[.m] import _x``, ``import Q._m``, and attribute chains ``a.b._x`` whose root
    name was bound by an import from another package Q (a module or any imported object).
    """
    tree = ast.parse(source, filename)
    others = set(PACKAGES) - {package}
    found = []
    bound = {}  # local name -> dotted origin in another package

    def origin_package(dotted):
        return dotted.split(".")[0] if dotted.split(".")[0] in others else None

    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            if not origin_package(node.module):
                continue
            if any(_private(p) for p in node.module.split(".")[1:]):
                found.append((node.lineno, f"from {node.module} import …"))
            for alias in node.names:
                if _private(alias.name):
                    found.append((node.lineno, f"from {node.module} import {alias.name}"))
                bound[alias.asname or alias.name] = f"{node.module}.{alias.name}"
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if not origin_package(alias.name):
                    continue
                if any(_private(p) for p in alias.name.split(".")[1:]):
                    found.append((node.lineno, f"import {alias.name}"))
                if alias.asname:
                    bound[alias.asname] = alias.name
                else:
                    bound[alias.name.split(".")[0]] = alias.name.split(".")[0]
    for node in ast.walk(tree):
        if not isinstance(node, ast.Attribute):
            continue
        chain = []
        base = node
        while isinstance(base, (ast.Attribute, ast.Call, ast.Subscript)):
            if isinstance(base, ast.Attribute):
                chain.append(base.attr)
                base = base.value
            else:  # lie.SO3.identity()._x, lie.f(x)[0]._y
                chain.append("()" if isinstance(base, ast.Call) else "[]")
                base = base.func if isinstance(base, ast.Call) else base.value
        if isinstance(base, ast.Name) and base.id in bound:
            # only the outermost attribute of each chain is reported (inner ones are
            # visited on their own)
            if _private(node.attr):
                dotted = ".".join([bound[base.id], *reversed(chain)])
                found.append((node.lineno, dotted))
    return sorted(set(found))


def test_cross_package_checker_finds_what_it_should():
    bad = {
        "from lie._numerics import sincos": 1,
        "from lie import _numerics": 1,
        "from lie.quaternion import _norm": 1,
        "import lie._numerics as nm": 1,
        "import lie\nlie._numerics.sincos(x)": 1,
        "import lie\nlie.quaternion._norm(x)": 1,
        "from lie import quaternion as q\nq._norm(x)": 1,
        "from lie import SO3\nSO3._from_parameters(x)": 1,
        "import lie.quaternion\nlie.quaternion._norm(x)": 1,
        "import lie\nlie.SO3.identity()._invalid(1.0)": 1,
        "import lie as L\nL.SO3(q)[0]._log()": 1,
    }
    for source, n in bad.items():
        assert len(cross_package_private_uses(source, "splines")) == n, source
    good = [
        "from . import _common\n_common._x(1)",
        "from ._common import helper",
        "from lie import quaternion\nquaternion.multiply(a, b)",
        "import lie\nlie.__version__",
        "import numpy as np\nnp._x",
        "from lie._numerics import sincos",  # within its own package
    ]
    for i, source in enumerate(good):
        package = "lie" if i == len(good) - 1 else "splines"
        assert cross_package_private_uses(source, package) == [], source


def test_no_cross_package_private_names():
    problems = []
    for package, path in _sources():
        for line, what in cross_package_private_uses(path.read_text("utf-8"), package, str(path)):
            problems.append(f"{path.relative_to(ROOT)}:{line}: {what}")
    assert not problems, "private names used across packages:\n" + "\n".join(problems)


@pytest.mark.parametrize("word", ["optimization_barrier", "platform_dependent"])
def test_backend_tricks_only_in_lie_numerics(word):
    allowed = ROOT / "lie" / "_numerics.py"
    where = [
        f"{path.relative_to(ROOT)}:{i}"
        for _, path in _sources()
        if path != allowed
        for i, line in enumerate(path.read_text("utf-8").splitlines(), 1)
        if word in line
    ]
    assert not where, f"{word} outside lie/_numerics.py: " + ", ".join(where)
    assert word in allowed.read_text("utf-8")


def _public_modules():
    for _, path in _sources():
        name = _module_name(path)
        if not any(_private(p) for p in name.split(".")):
            yield name


@pytest.mark.parametrize("name", list(_public_modules()))
def test_public_module_has_documented_all(name):
    module = importlib.import_module(name)
    assert inspect.getdoc(module), f"{name} has no module docstring"
    assert "__all__" in vars(module), f"{name} has no __all__"
    exported = module.__all__
    assert len(set(exported)) == len(exported), f"{name}.__all__ has duplicates"
    missing = [n for n in exported if not hasattr(module, n)]
    assert not missing, f"{name}.__all__ names missing attributes: {missing}"
    undocumented = []
    for n in exported:
        obj = getattr(module, n)
        # the object's own docstring: not one an instance inherits from its class (a
        # wrapped function, e.g. jax.custom_jvp, carries the function's own)
        doc = getattr(obj, "__doc__", None)
        plain = inspect.isclass(obj) or inspect.ismodule(obj) or inspect.isroutine(obj)
        if not plain and doc is getattr(type(obj), "__doc__", None):
            doc = None
        if not (doc and doc.strip()):
            undocumented.append(n)
    assert not undocumented, f"{name}: no docstring for {undocumented}"


# ---------------------------------------------------------------------------------------
# lie is the foundation: it never imports splines or smoothing (not even lazily, inside a
# function), and its own modules import each other without a circle.

UPPER = ("splines", "smoothing")


def upward_imports(source, filename="<source>"):
    """(line, module) for every import of splines or smoothing anywhere in `source`: import
    statements at any depth, and ``importlib.import_module`` / ``__import__`` of a
    constant name."""
    found = []
    for node in ast.walk(ast.parse(source, filename)):
        names = []
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names = [node.module]
        elif isinstance(node, ast.Call) and node.args:
            func = node.func
            called = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", "")
            arg = node.args[0]
            if called in ("import_module", "__import__") and isinstance(arg, ast.Constant):
                names = [str(arg.value)]
        found += [(node.lineno, n) for n in names if n.split(".")[0] in UPPER]
    return found


def intra_imports(source, module, modules, filename="<source>"):
    """The modules of `modules` (dotted names) that `module` imports, at any depth."""
    package = module if module in ("lie",) else module.rsplit(".", 1)[0]
    out = set()
    for node in ast.walk(ast.parse(source, filename)):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name in modules}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            subs = {f"{target}.{a.name}" for a in node.names} & set(modules)
            out |= subs or ({target} & set(modules))
    out.discard(module)
    return out


def find_cycle(graph):
    """One import circle of `graph` (module -> imported modules) as a list, or None."""
    state = {}

    def visit(node, path):
        state[node] = "open"
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == "open":
                return [*path[path.index(nxt) :], nxt]
            if nxt not in state:
                cycle = visit(nxt, [*path, nxt])
                if cycle:
                    return cycle
        state[node] = "done"
        return None

    for start in sorted(graph):
        if start not in state:
            cycle = visit(start, [start])
            if cycle:
                return cycle
    return None


def test_import_checkers_find_what_they_should():
    bad = [
        "import splines",
        "from smoothing import smooth",
        "def f():\n    import splines.piecewise as p\n    return p",
        "import importlib\nimportlib.import_module('smoothing')",
        "__import__('splines')",
    ]
    for source in bad:
        assert len(upward_imports(source)) == 1, source
    assert upward_imports("import numpy\nfrom . import splines_helper") == []
    modules = {"lie", "lie.a", "lie.b", "lie.c"}
    assert intra_imports("from . import b\nfrom .c import x", "lie.a", modules) == {
        "lie.b",
        "lie.c",
    }
    assert intra_imports("def f():\n    from .a import g", "lie.b", modules) == {"lie.a"}
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b", "c"}, "b": {"c"}, "c": set()}) is None


def test_lie_never_imports_splines_or_smoothing():
    where = [
        f"{path.relative_to(ROOT)}:{line}: {name}"
        for package, path in _sources()
        if package == "lie"
        for line, name in upward_imports(path.read_text("utf-8"), str(path))
    ]
    assert not where, "lie imports a package above it:\n" + "\n".join(where)


def test_no_import_circle_inside_lie():
    paths = {_module_name(p): p for package, p in _sources() if package == "lie"}
    graph = {
        name: intra_imports(path.read_text("utf-8"), name, set(paths), str(path))
        for name, path in paths.items()
        if name != "lie"  # the package's __init__ imports its modules; they never import it
    }
    assert "lie" not in set().union(*graph.values()), "a module of lie imports the package"
    assert find_cycle(graph) is None, "import circle: " + " -> ".join(find_cycle(graph))
