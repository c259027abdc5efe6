"""Old module paths kept for one release: each is an alias of the module's new home.

An old module (``rigidseg/window_merge.py``) holds one call, ``moved(__name__, NEW)``: it
warns once and puts the new module in ``sys.modules`` under the old name, so
``import rigidseg.window_merge`` and ``from rigidseg.window_merge import merge_static``
give the very module ``rigidseg.dynamic.window_merge`` (patching one patches the other).
"""
from __future__ import annotations

import importlib
import sys
import warnings


def moved(old: str, new: str) -> None:
    """Make ``old`` an alias of ``new``, with a DeprecationWarning naming the new path."""
    warnings.warn(f"{old} has moved to {new}; the old path goes in the next release",
                  DeprecationWarning, stacklevel=3)
    sys.modules[old] = importlib.import_module(new)
