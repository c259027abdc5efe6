"""Every example in the package's docstrings runs (doctest), module by module."""
from __future__ import annotations

import doctest
import importlib
import pkgutil

import pytest

import rigidseg

#: modules that need an optional program or package to import
OPTIONAL = {"rigidseg.blender.bake": "runs inside Blender (bpy)", "rigidseg.blender.addon": "runs inside Blender (bpy)"}


def _modules():
    names = ["rigidseg"]
    for info in pkgutil.walk_packages(rigidseg.__path__, "rigidseg."):
        if not info.name.endswith(".__main__"):  # runs the command line when imported
            names.append(info.name)
    return sorted(names)


@pytest.mark.parametrize("name", _modules())
def test_docstring_examples_run(name):
    if name in OPTIONAL:
        pytest.skip(OPTIONAL[name])
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # old module paths that re-export
        module = importlib.import_module(name)
    finder = doctest.DocTestFinder(exclude_empty=True)
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    for test in finder.find(module, name, extraglobs={"np": __import__("numpy")}):
        if test.examples:
            runner.run(test)
    result = runner.summarize(verbose=False)
    assert result.failed == 0, f"{result.failed} of {result.attempted} examples failed in {name}"
