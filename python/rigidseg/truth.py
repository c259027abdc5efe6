"""Moved to :mod:`rigidseg.evaluation.truth`; this old path goes in the next release."""
from .deprecated import moved

moved(__name__, "rigidseg.evaluation.truth")
