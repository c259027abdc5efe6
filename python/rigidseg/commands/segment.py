"""Moved to :mod:`rigidseg.cli.segment`; this old path goes in the next release."""
from ..deprecated import moved

moved(__name__, "rigidseg.cli.segment")
