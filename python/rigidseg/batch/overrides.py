"""Parameter values given as text (CSV cells) or JSON, turned into :class:`rigidseg.Params`
values of the right type."""
from __future__ import annotations

import dataclasses
import functools
import typing
from typing import Any, Tuple

from ..errors import InputError
from ..params import Params

_FIELDS = {f.name for f in dataclasses.fields(Params)}


@functools.lru_cache(maxsize=None)
def _hints() -> dict:
    """Params' field types, resolved once, when first needed (not at import)."""
    try:
        return typing.get_type_hints(Params)
    except Exception:  # noqa: BLE001 - an annotation that cannot be resolved: use the defaults' types
        return {f.name: type(f.default) if f.default not in (None, dataclasses.MISSING) else str
                for f in dataclasses.fields(Params)}


def param_name(where, key: str) -> str:
    """The :class:`Params` field named by ``key`` (``min-cluster-size`` or ``min_cluster_size``)."""
    name = key.strip().replace("-", "_")
    if name not in _FIELDS:
        raise InputError(f"{where}: unknown column or parameter {key!r} (the columns are input, name, "
                         "truth and rigidseg parameters such as mode, window, min-cluster-size)")
    return name


def _kind(name: str) -> Tuple[type, bool]:
    """The field's type without ``Optional``, and whether it may be None."""
    hint = _hints()[name]
    args = typing.get_args(hint)
    inner = [a for a in args if a is not type(None)]
    return (inner[0] if inner else hint), type(None) in args


def parse_cell(where: str, column: str, text: str) -> Any:
    """A CSV cell as the type of the parameter ``column`` (``none`` for an optional one)."""
    name = column.strip().replace("-", "_")
    kind, optional = _kind(name)
    if optional and text.lower() in ("none", "null"):
        return None
    try:
        if kind is bool:
            if text.lower() not in ("true", "false", "yes", "no", "1", "0"):
                raise ValueError(text)
            return text.lower() in ("true", "yes", "1")
        if kind is int:
            return int(text)
        if kind is float:
            return float(text)
    except ValueError:
        raise InputError(f"{where}: {column} must be {'true or false' if kind is bool else kind.__name__}, "
                         f"got {text!r}") from None
    return text


def coerce(name: str, value: Any) -> Any:
    """``value`` with an integer given for a float parameter made a float (so that 3 and
    3.0 give the same parameters' hash)."""
    kind, _ = _kind(name)
    if kind is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    return value


def canonical(params: Params) -> dict:
    """``params.to_dict()`` with every value of its field's type."""
    return {k: coerce(k, v) for k, v in params.to_dict().items()}
