"""The one parameter set shared by the Python API, the command line and summary.json.

:class:`Params` (:mod:`.fields`) holds every parameter; :mod:`.validation` their allowed
values and checks, :mod:`.presets` the named sets and the values resolved per kind of
input, :mod:`.units` the unit of each field, :mod:`.text` the parsing of values given as text.
"""
from .fields import Params
from .presets import AUTO, KINDS, PRESETS, RETIRED
from .units import INVARIANT, UNITS
from .text import field_type, parse_assignment, parse_value, unknown_name
from .validation import (BOUNDARY_MODES, DISTANCES, EIGENGAP_MODES, LENGTH_UNITS, MAX_INT, MAX_RINGS, MODES,
                         MOTIONS, PREDICTIONS, SEQUENCE_KINDS, parse_frames, validate_params)

__all__ = ["Params", "AUTO", "INVARIANT", "KINDS", "PRESETS", "RETIRED", "UNITS", "field_type", "parse_assignment",
           "parse_value", "unknown_name",
           "BOUNDARY_MODES", "DISTANCES", "EIGENGAP_MODES", "LENGTH_UNITS", "MAX_INT", "MAX_RINGS", "MODES",
           "MOTIONS", "PREDICTIONS", "SEQUENCE_KINDS", "parse_frames", "validate_params"]
