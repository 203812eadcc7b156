"""dir() of `splines` and of its public spline modules lists public names only, each of
them an attribute."""

import importlib
import pkgutil

import pytest

import splines

MODULES = ["park_ravani", "piecewise", "interpolate", "shoemake"]


def test_package_dir_is_all_and_the_public_submodules():
    public_modules = {
        m.name for m in pkgutil.iter_modules(splines.__path__) if not m.name.startswith("_")
    }
    names = dir(splines)
    assert names == sorted(names)
    assert set(names) == set(splines.__all__) | public_modules
    assert not [n for n in names if n.startswith("_")]
    for name in names:
        assert getattr(splines, name) is not None, name


@pytest.mark.parametrize("name", MODULES)
def test_module_dir_is_its_all(name):
    module = importlib.import_module(f"splines.{name}")
    assert dir(module) == list(module.__all__)
    for n in dir(module):
        assert not n.startswith("_") and hasattr(module, n), n
