"""Moved to :mod:`rigidseg.unconstrained.tracked`; this old path goes in the next release."""
from .deprecated import moved

moved(__name__, "rigidseg.unconstrained.tracked")
