"""Moved to :mod:`rigidseg.dynamic.window_merge`; this old path goes in the next release."""
from .deprecated import moved

moved(__name__, "rigidseg.dynamic.window_merge")
