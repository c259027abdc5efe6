"""Moved to :mod:`rigidseg.datasets.synthetic`; this old path goes in the next release."""
from .deprecated import moved

moved(__name__, "rigidseg.datasets.synthetic")
