"""Moved: reading to :mod:`rigidseg.io.usd`, writing to :mod:`rigidseg.export.usd`; this old
path goes in the next release."""
import warnings

from .export.usd import write_usd
from .io.usd import USD_EXTENSIONS, read_usd

__all__ = ["USD_EXTENSIONS", "read_usd", "write_usd"]

warnings.warn("rigidseg.usd has moved to rigidseg.io.usd (read_usd) and rigidseg.export.usd (write_usd); "
              "the old path goes in the next release", DeprecationWarning, stacklevel=2)
