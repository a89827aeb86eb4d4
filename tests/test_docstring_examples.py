"""The examples in the package's docstrings run and print what they show."""

import doctest
import importlib
import pkgutil

import pytest

import deepv2cd

MODULES = sorted(m.name for m in pkgutil.walk_packages(deepv2cd.__path__, "deepv2cd.")
                 if not m.name.startswith("deepv2cd.commands") and m.name != "deepv2cd.__main__")


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name):
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE, verbose=False)
    assert result.failed == 0, f"{result.failed} of {result.attempted} examples failed in {name}"
