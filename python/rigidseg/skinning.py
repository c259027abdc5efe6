"""Moved to :mod:`rigidseg.datasets.skinning`; this old path goes in the next release."""
from .deprecated import moved

moved(__name__, "rigidseg.datasets.skinning")
