"""Moved to :mod:`rigidseg.export.writers`; this old path goes in the next release."""
from .deprecated import moved

moved(__name__, "rigidseg.export.writers")
