"""Segment a whole dataset: every sequence of a folder or manifest, one task each, on a
local pool or an existing ``dask.distributed`` cluster, resumably.

* ``rigidseg.batch(inputs, out, ...)`` calls :func:`rigidseg.batch.api.batch`, which runs
  it and returns the index as a DataFrame; ``rigidseg batch INPUTS --out DIR`` is the
  same from the command line.
* :mod:`~rigidseg.batch.discover` and :mod:`~rigidseg.batch.manifest` say what the
  sequences are and what they are named; :mod:`~rigidseg.batch.task` computes one;
  :mod:`~rigidseg.batch.engine` runs the tasks; :mod:`~rigidseg.batch.records` and
  :mod:`~rigidseg.batch.fingerprint` decide what a rerun can reuse;
  :mod:`~rigidseg.batch.index` and :mod:`~rigidseg.batch.report` show the results.

Nothing here imports pandas or Dask until a batch runs (they come with the ``batch``
extra: ``pip install 'rigidseg[batch]'``).
"""
import inspect as _inspect
import sys as _sys
import types as _types

from .api import batch

__all__ = ["batch"]
__signature__ = _inspect.signature(batch)


class _CallableModule(_types.ModuleType):
    """This package, callable as :func:`batch`: ``rigidseg.batch(...)`` runs a batch while
    ``rigidseg.batch.report`` and the other submodules stay reachable as attributes (a
    function named like its package would hide them)."""

    def __call__(self, *args, **kwargs):
        return batch(*args, **kwargs)


_sys.modules[__name__].__class__ = _CallableModule
