"""Moved to :mod:`rigidseg.dynamic.skin_assignment`; this old path goes in the next release."""
from .deprecated import moved

moved(__name__, "rigidseg.dynamic.skin_assignment")
