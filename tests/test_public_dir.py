"""`dir()` of every public module lists its public names only: `__all__` (and, for a
package, its public submodules), no imported helpers, no private names."""

import importlib
import pkgutil

import pytest


def _public_modules():
    names = []
    for top in ("lie", "splines", "smoothing"):
        stack = [top]
        while stack:
            name = stack.pop()
            names.append(name)
            module = importlib.import_module(name)
            if hasattr(module, "__path__"):
                stack += [
                    f"{name}.{m.name}"
                    for m in pkgutil.iter_modules(module.__path__)
                    if not m.name.startswith("_")
                ]
    return sorted(names)


@pytest.mark.parametrize("name", _public_modules())
def test_dir_lists_public_names_only(name):
    module = importlib.import_module(name)
    public = set(module.__all__)
    if hasattr(module, "__path__"):
        public |= {m.name for m in pkgutil.iter_modules(module.__path__)}
    listed = {x for x in dir(module) if not (x.startswith("__") and x.endswith("__"))}
    assert listed <= public, sorted(listed - public)
    assert not any(x.startswith("_") for x in listed), sorted(listed)
    assert set(module.__all__) <= set(dir(module))
