"""CSV and JSON manifests: one row per sequence.

CSV: a header with ``input`` and optionally ``name`` and ``truth``; every other column
is a parameter of :class:`rigidseg.Params` (``window`` or ``min-cluster-size``), an empty
cell meaning "the batch's value". JSON: a list of objects (or ``{"sequences": [...]}``)
with ``input`` and optionally ``name``, ``truth`` and ``params`` (an object of parameter
values). Relative paths are relative to the manifest's folder and must stay inside it.

Examples
--------
A CSV manifest::

    input,name,truth,mode
    takes/walk,,takes/walk/truth.npz,
    takes/run.npz,run-global,,global
"""
from __future__ import annotations

import csv
import json
import os
from pathlib import Path
from typing import Any, Dict, List

from ..errors import InputError
from .entries import Entry, check_name
from .overrides import coerce, param_name, parse_cell

_ROW_KEYS = ("input", "name", "truth")


def read_manifest(path: Path) -> List[Entry]:
    """The entries of a ``.csv`` or ``.json`` manifest.

    Raises
    ------
    InputError
        Naming the manifest and row: unreadable file, missing ``input``, unknown column or
        parameter, a value of the wrong type, a relative path leaving the manifest's folder.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such file")
    rows = _csv_rows(path) if path.suffix.lower() == ".csv" else _json_rows(path)
    if not rows:
        raise InputError(f"{path}: the manifest lists no sequence")
    return [_entry(path, where, row) for where, row in rows]


def _csv_rows(path: Path):
    try:
        with open(path, newline="", encoding="utf-8-sig") as fh:
            reader = csv.DictReader(fh)
            if not reader.fieldnames or "input" not in [c.strip() for c in reader.fieldnames]:
                raise InputError(f"{path}: the first line must be a header with an 'input' column")
            out = []
            for i, raw in enumerate(reader, start=2):
                if None in raw:
                    raise InputError(f"{path} line {i}: more cells than the header has columns")
                row = {k.strip(): (v or "").strip() for k, v in raw.items()}
                params = {param_name(path, k): parse_cell(f"{path} line {i}", k, v)
                          for k, v in row.items() if k not in _ROW_KEYS and v != ""}
                out.append((f"{path} line {i}", {"input": row.get("input", ""), "name": row.get("name") or None,
                                                 "truth": row.get("truth") or None, "params": params}))
            return out
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise InputError(f"{path}: not a readable CSV file ({exc})") from None


def _json_rows(path: Path):
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise InputError(f"{path}: not a readable JSON file ({exc})") from None
    if isinstance(data, dict) and set(data) == {"sequences"}:
        data = data["sequences"]
    if not isinstance(data, list):
        raise InputError(f"{path}: a JSON manifest is a list of objects (or {{\"sequences\": [...]}})")
    out = []
    for i, row in enumerate(data):
        where = f"{path} item {i}"
        if not isinstance(row, dict):
            raise InputError(f"{where}: an object with 'input' was expected, got {type(row).__name__}")
        unknown = sorted(set(row) - set(_ROW_KEYS) - {"params"})
        if unknown:
            raise InputError(f"{where}: unknown key(s) {', '.join(unknown)} (keys: input, name, truth, params)")
        params = row.get("params") or {}
        if not isinstance(params, dict):
            raise InputError(f"{where}: 'params' must be an object of parameter values")
        names = {k: param_name(where, k) for k in params}
        params = {names[k]: coerce(names[k], v) for k, v in params.items()}
        out.append((where, {"input": row.get("input"), "name": row.get("name"), "truth": row.get("truth"),
                            "params": params}))
    return out


def _entry(manifest: Path, where: str, row: Dict[str, Any]) -> Entry:
    for key in ("input", "name", "truth"):
        if row[key] is not None and not isinstance(row[key], str):
            raise InputError(f"{where}: '{key}' must be a string, got {row[key]!r}")
    if not row["input"]:
        raise InputError(f"{where}: no input")
    source = _inside(manifest, where, row["input"])
    truth = _inside(manifest, where, row["truth"]) if row["truth"] else None
    name = check_name(row["name"], where) if row["name"] else _default_name(source)
    check_name(name, where)
    return Entry(input=source, base_name=name, truth=truth, overrides=row["params"], where=where)


def _default_name(source: str) -> str:
    path = Path(source)
    if any(c in source for c in "*?["):
        return path.parent.name
    return path.name if path.is_dir() or not path.suffix else path.stem


def _inside(manifest: Path, where: str, text: str) -> str:
    """``text`` as an absolute path; a relative one must not leave the manifest's folder."""
    folder = Path(os.path.abspath(manifest)).parent
    if os.path.isabs(text):
        return os.path.normpath(text)
    rel = os.path.normpath(text)
    if rel == os.pardir or rel.startswith(os.pardir + os.sep):
        raise InputError(f"{where}: {text!r} leaves the manifest's folder {folder} (relative paths "
                         "must stay inside it; give an absolute path to read from elsewhere)")
    return str(folder / rel)
