"""Moved to :mod:`rigidseg.cli.remesh`; this old path goes in the next release."""
from ..deprecated import moved

moved(__name__, "rigidseg.cli.remesh")
