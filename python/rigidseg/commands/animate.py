"""Moved to :mod:`rigidseg.cli.animate`; this old path goes in the next release."""
from ..deprecated import moved

moved(__name__, "rigidseg.cli.animate")
