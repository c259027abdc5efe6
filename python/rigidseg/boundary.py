"""Moved to :mod:`rigidseg.dynamic.boundary`; this old path goes in the next release."""
from .deprecated import moved

moved(__name__, "rigidseg.dynamic.boundary")
