"""Moved to :mod:`rigidseg.unconstrained.registration_chain`; this old path goes in the next release."""
from .deprecated import moved

moved(__name__, "rigidseg.unconstrained.registration_chain")
