"""Parameter values given as text (CSV cells) or JSON, turned into :class:`rigidseg.Params`
values of the right type."""
from __future__ import annotations

import dataclasses
from typing import Any

from ..errors import InputError
from ..params import Params, field_type, parse_value

_FIELDS = {f.name for f in dataclasses.fields(Params)}


def param_name(where, key: str) -> str:
    """The :class:`Params` field named by ``key`` (``min-cluster-size`` or ``min_cluster_size``)."""
    name = key.strip().replace("-", "_")
    if name not in _FIELDS:
        raise InputError(f"{where}: unknown column or parameter {key!r} (the columns are input, name, "
                         "truth and rigidseg parameters such as mode, window, min-cluster-size)")
    return name


def parse_cell(where: str, column: str, text: str) -> Any:
    """A CSV cell as the type of the parameter ``column`` (:func:`rigidseg.params.parse_value`)."""
    try:
        return parse_value(column.strip().replace("-", "_"), text)
    except InputError as exc:
        raise InputError(f"{where}: {exc}") from None


def coerce(name: str, value: Any) -> Any:
    """``value`` with an integer given for a float parameter made a float (so that 3 and
    3.0 give the same parameters' hash)."""
    kind, _ = field_type(name)
    if kind is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    return value


def canonical(params: Params) -> dict:
    """``params.to_dict()`` with every value of its field's type."""
    return {k: coerce(k, v) for k, v in params.to_dict().items()}
