"""The scripts in examples/ run, and the numpydoc examples of the result, reader,
viewer, picture, plot and export modules hold (doctests)."""
from __future__ import annotations

import doctest
import importlib
import pathlib
import subprocess
import sys

import pytest

EXAMPLES = pathlib.Path(__file__).resolve().parent.parent / "examples"
SCRIPTS = sorted(EXAMPLES.glob("*.py"))
DOCTEST_MODULES = ["rigidseg.segmentation", "rigidseg.io.load", "rigidseg.viz.view", "rigidseg.viz.render",
                   "rigidseg.viz.plots", "rigidseg.export.writers", "rigidseg.io.npz", "rigidseg.io.objects"]


def test_there_are_examples():
    assert len(SCRIPTS) >= 3


@pytest.mark.parametrize("script", SCRIPTS, ids=[p.name for p in SCRIPTS])
def test_example_runs(script, tmp_path):
    run = subprocess.run([sys.executable, str(script), str(tmp_path)], capture_output=True, text=True,
                         timeout=600, cwd=tmp_path)
    assert run.returncode == 0, run.stderr[-3000:]
    assert run.stdout.strip()
    assert any(tmp_path.iterdir())


@pytest.mark.parametrize("name", DOCTEST_MODULES)
def test_doctests(name):
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0, f"{name} has no example"
    assert result.failed == 0
