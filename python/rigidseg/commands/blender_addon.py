"""Moved to :mod:`rigidseg.cli.blender_addon`; this old path goes in the next release."""
from ..deprecated import moved

moved(__name__, "rigidseg.cli.blender_addon")
