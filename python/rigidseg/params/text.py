"""Parameter values given as text (a command line's ``--set NAME=VALUE``, a manifest's
cells): each field's type, the value parsed as it, and the error for an unknown name."""
from __future__ import annotations

import dataclasses
from typing import Any, Tuple

from ..errors import InputError
from .fields import Params
from .presets import RETIRED, retired_message
from .validation import shown


def field_type(name: str) -> Tuple[type, bool]:
    """The type of the :class:`Params` field ``name`` without ``Optional``, and whether it may be None."""
    import typing

    hint = typing.get_type_hints(Params)[name]
    args = [a for a in typing.get_args(hint) if a is not type(None)]
    if typing.get_origin(hint) in (tuple, Tuple):
        return tuple, False
    return (args[0] if args else hint), type(None) in typing.get_args(hint)


def unknown_name(name: str, where: str = "parameter") -> InputError:
    """The error for a name that is no :class:`Params` field, naming the nearest field."""
    import difflib

    if name in RETIRED:
        return InputError(retired_message(name))
    near = difflib.get_close_matches(name, [f.name for f in dataclasses.fields(Params)], n=1)
    hint = f"; did you mean {near[0]!r}?" if near else ""
    return InputError(f"unknown {where} {name!r}{hint} (the parameters are the fields of rigidseg.Params)")


def parse_value(name: str, text: str) -> Any:
    """The text ``text`` (a command line's ``--set name=text``) as a value of field ``name``.

    Integers, numbers, ``true``/``false``, comma-separated numbers for a tuple, ``none``
    for a field that may be None; strings as they are. The value's range is checked
    later, by :meth:`Params.validate`.

    Examples
    --------
    >>> parse_value("window", "7"), parse_value("skip_rigid", "false"), parse_value("recheck_frames", "none")
    (7, False, None)
    >>> parse_value("match_patch_radii", "0,0.1")
    (0.0, 0.1)
    """
    if name not in {f.name for f in dataclasses.fields(Params)}:
        raise unknown_name(name)
    kind, optional = field_type(name)
    text = str(text).strip()
    if optional and text.lower() in ("none", "null"):
        return None
    what = {bool: "true or false", int: "an integer", float: "a number",
            tuple: "comma-separated numbers"}.get(kind, "a string")
    try:
        if kind is bool:
            words = {"true": True, "yes": True, "on": True, "1": True, "false": False, "no": False, "off": False,
                     "0": False}
            return words[text.lower()]
        if kind is int:
            return int(text)
        if kind is float:
            return float(text)
        if kind is tuple:
            return tuple(float(x) for x in text.strip("[]()").split(",") if x.strip())
    except (KeyError, ValueError):
        raise InputError(f"{name} must be {what}{' or none' if optional else ''}, got {shown(text)}") from None
    return text


def parse_assignment(text: str) -> Tuple[str, Any]:
    """``NAME=VALUE`` as ``(name, value)`` (:func:`parse_value`); ``-`` in NAME may stand for ``_``."""
    name, sep, value = str(text).partition("=")
    name = name.strip().replace("-", "_")
    if not sep or not name:
        raise InputError(f"--set takes NAME=VALUE, got {shown(text)}")
    return name, parse_value(name, value)
