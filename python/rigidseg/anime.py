"""Moved to :mod:`rigidseg.io.anime`; this old path goes in the next release."""
from .deprecated import moved

moved(__name__, "rigidseg.io.anime")
