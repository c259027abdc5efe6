"""Moved to :mod:`rigidseg.unconstrained.surface`; this old path goes in the next release."""
from .deprecated import moved

moved(__name__, "rigidseg.unconstrained.surface")
