"""Moved to :mod:`rigidseg.unconstrained.matching`; this old path goes in the next release."""
from .deprecated import moved

moved(__name__, "rigidseg.unconstrained.matching")
