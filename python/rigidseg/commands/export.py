"""Moved to :mod:`rigidseg.cli.export`; this old path goes in the next release."""
from ..deprecated import moved

moved(__name__, "rigidseg.cli.export")
