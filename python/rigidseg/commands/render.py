"""Moved to :mod:`rigidseg.cli.render`; this old path goes in the next release."""
from ..deprecated import moved

moved(__name__, "rigidseg.cli.render")
