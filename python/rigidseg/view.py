"""Moved to :mod:`rigidseg.viz.view`; this old path goes in the next release."""
from .deprecated import moved

moved(__name__, "rigidseg.viz.view")
