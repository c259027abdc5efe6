"""The sequences of a batch before they run: where each comes from, and its name."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional, Tuple

from ..errors import InputError
from .layout import RESERVED


@dataclass
class Entry:
    """One sequence found in a folder or listed in a manifest.

    Attributes
    ----------
    input : str
        Absolute path of the sequence (folder, file or glob pattern).
    base_name : str
        Its name before collisions are resolved (sub-folder or file stem, or the
        manifest's ``name``).
    truth : str, optional
        A ``truth.npz`` (``rigidseg animate``) to score the result against.
    truth_auto : bool
        The truth was found beside the frames, not given: used only when it holds the
        arrays of ``rigidseg animate``.
    overrides : dict
        Per-sequence parameter values (manifest columns).
    where : str
        How messages name the entry (e.g. ``"manifest.csv row 3"``).
    error : str, optional
        Known before running: the entry is recorded as failed with this message.
    """

    input: str
    base_name: str
    truth: Optional[str] = None
    truth_auto: bool = False
    overrides: Dict[str, Any] = field(default_factory=dict)
    where: str = ""
    error: Optional[str] = None


def check_name(name: str, where: str) -> str:
    """``name`` if it can name a result folder inside the batch's folder."""
    bad = (not name or name in (".", "..") or name.startswith(".") or any(c in name for c in "/\\\0")
           or name in RESERVED)
    if bad:
        raise InputError(f"{where}: {name!r} cannot name a result folder (one path component, "
                         f"not starting with '.', not {', '.join(sorted(RESERVED))})")
    return name


def assign_names(entries: List[Entry]) -> List[Tuple[str, Optional[str]]]:
    """``(name, collision_of)`` per entry, in order: the first entry of a base name keeps
    it, later ones get ``-2``, ``-3``, ... (never another entry's base name). Names are
    compared case-insensitively, as some file systems do."""
    bases = {e.base_name.lower() for e in entries}
    taken: set = set()
    out: List[Tuple[str, Optional[str]]] = []
    for e in entries:
        name, k = e.base_name, 1
        while name.lower() in taken or (k > 1 and name.lower() in bases):
            k += 1
            name = f"{e.base_name}-{k}"
        taken.add(name.lower())
        out.append((name, e.base_name if k > 1 else None))
    return out
