"""The files of a result folder: ``.npz`` archives written member by member, and
``summary.json``, ``labels.npz`` and ``motions.npz`` read back and checked
(:meth:`rigidseg.Segmentation.save` and :meth:`~rigidseg.Segmentation.load`)."""
from __future__ import annotations

import json
import zipfile
from pathlib import Path
from typing import Dict, Iterable, List, Optional, Tuple, Union

import numpy as np

from .errors import InputError
from .params import MODES, Params

#: Per frame of motions.npz: cluster ids, transforms to the next frame and residuals (None on the last frame).
MotionArrays = Tuple[np.ndarray, Optional[np.ndarray], Optional[np.ndarray]]


def write_npz(path: Union[str, Path], arrays: Iterable[Tuple[str, np.ndarray]], compress: bool = False) -> None:
    """Write ``(name, array)`` pairs as an ``.npz`` archive (what ``np.savez`` writes, or
    ``np.savez_compressed`` with ``compress``, without their keyword arguments: any frame
    name, e.g. ``file`` or ``allow_pickle``, is a member name like any other)."""
    method = zipfile.ZIP_DEFLATED if compress else zipfile.ZIP_STORED
    with zipfile.ZipFile(path, "w", compression=method, allowZip64=True) as zf:
        for name, array in arrays:
            with zf.open(f"{name}.npy", "w", force_zip64=True) as fh:
                np.lib.format.write_array(fh, np.asanyarray(array), allow_pickle=False)


def read_summary(out_dir: Path) -> Tuple[object, Path]:
    """The parsed summary.json of a result folder (not yet checked), and its path.

    Raises
    ------
    InputError
        When ``out_dir`` is no folder, lacks one of the result's three files, or its
        summary.json is not JSON.
    """
    if not out_dir.is_dir():
        raise InputError(f"{out_dir}: no such result folder")
    for name in ("summary.json", "labels.npz", "motions.npz"):
        if not (out_dir / name).is_file():
            raise InputError(f"{out_dir}: not a rigidseg result (no {name})")
    where = out_dir / "summary.json"
    try:
        summary = json.loads((out_dir / "summary.json").read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise InputError(f"{where}: not valid JSON ({exc})") from None
    return summary, where


def check_summary(summary, where: Path) -> Tuple[List[str], List[int]]:
    """The frame names and cluster counts of a summary.json, checked."""
    if not isinstance(summary, dict):
        raise InputError(f"{where}: must hold a JSON object, it holds a {type(summary).__name__}")
    try:  # NaN and Infinity are not JSON: the viewer's page could not parse them
        json.dumps(summary, allow_nan=False)
    except ValueError:
        raise InputError(f"{where}: holds NaN or Infinity") from None
    for name, kind in (("frames", list), ("num_clusters", list), ("mode", str), ("sequence", str), ("input", str)):
        if name not in summary:
            raise InputError(f"{where}: no '{name}' entry (not a rigidseg result?)")
        if not isinstance(summary[name], kind):
            raise InputError(f"{where}: '{name}' must be a {kind.__name__}, it is {summary[name]!r:.60}")
    keys = summary["frames"]
    if not keys:
        raise InputError(f"{where}: 'frames' is empty")
    for k in keys:
        # frame names become file names (export --ply): plain names only
        if not isinstance(k, str) or not k or k in (".", "..") or any(c in k for c in "/\\\0"):
            raise InputError(f"{where}: frame name {k!r:.60} is not a plain file name")
    if len(set(keys)) != len(keys):
        raise InputError(f"{where}: 'frames' names a frame twice")
    counts = summary["num_clusters"]
    if len(counts) != len(keys) or not all(isinstance(c, int) and not isinstance(c, bool) and c >= 0 for c in counts):
        raise InputError(f"{where}: 'num_clusters' must hold one count per frame ({len(keys)})")
    if summary["mode"] not in MODES:
        raise InputError(f"{where}: unknown mode {summary['mode']!r:.60}")
    if summary["sequence"] not in ("dynamic", "unconstrained"):
        raise InputError(f"{where}: unknown sequence kind {summary['sequence']!r:.60}")
    return list(keys), list(counts)


def read_labels(path: Path, keys: List[str]) -> List[np.ndarray]:
    """Every frame's labels from labels.npz: one array per frame, or a global result's one
    labelling repeated (the same array object) for every frame."""
    from .io import NpzArchive

    labels = []
    with NpzArchive(path, "labels.npz file") as z:
        shared = "global/labels" in z
        for k in keys:
            if shared:  # a global result's one labelling: every frame's, in memory once
                if labels:
                    labels.append(labels[0])
                    continue
                k = "global/labels"
            if k not in z:
                raise InputError(f"{z.path}: frame {k!r} of summary.json has no labels")
            lab = z[k]
            if lab.ndim != 1 or not np.issubdtype(lab.dtype, np.integer) or (lab.size and lab.min() < -1):
                raise InputError(f"{z.path}: the labels of frame {k!r} must be one integer >= -1 per "
                                 f"vertex, they are {lab.dtype} of shape {lab.shape}")
            labels.append(lab)
    return labels


def read_motions(path: Path, keys: List[str]) -> Tuple[List[MotionArrays], Optional[np.ndarray], Optional[np.ndarray]]:
    """Per frame the arrays of its :class:`~rigidseg.segmentation.FrameMotion`, and the
    global cluster ids and transforms from frame 0 (None unless a global result has them)."""
    from .io import NpzArchive

    motions = []
    gids = gT = None
    with NpzArchive(path, "motions.npz file") as z:
        for k in keys:
            ids = result_array(z, f"cluster_ids/{k}", np.integer, (None,))
            has_next = f"to_next/{k}" in z
            to_next = result_array(z, f"to_next/{k}", np.floating, (len(ids), 4, 4)) if has_next else None
            residual = result_array(z, f"residual/{k}", np.floating, (len(ids),)) if has_next else None
            motions.append((ids, to_next, residual))
        if "global/transforms" in z:
            gids = result_array(z, "global/cluster_ids", np.integer, (None,))
            gT = result_array(z, "global/transforms", np.floating, (len(gids), len(keys), 4, 4))
    return motions, gids, gT


def result_array(z, key: str, kind, shape: tuple) -> np.ndarray:
    """Member ``key`` of a result archive, of dtype ``kind`` and ``shape`` (None: any
    length), finite."""
    if key not in z:
        raise InputError(f"{z.path}: no array {key!r}")
    a = z[key]
    ok = np.issubdtype(a.dtype, kind) and a.ndim == len(shape)
    ok = ok and all(want is None or want == got for want, got in zip(shape, a.shape))
    if not ok:
        want = "(" + ", ".join("n" if w is None else str(w) for w in shape) + ")"
        raise InputError(f"{z.path}: {key!r} should be {kind.__name__} of shape {want}, it is "
                         f"{a.dtype} of shape {a.shape}")
    if np.issubdtype(a.dtype, np.floating) and not np.isfinite(a).all():
        raise InputError(f"{z.path}: {key!r} holds NaN or infinite values")
    return a


def summary_events(summary: dict, where: Path, num_frames: int) -> list:
    """summary.json's ``events``, checked: objects with a frame number and a type."""
    events = summary.get("events", [])
    if not isinstance(events, list) or not all(
            isinstance(e, dict) and isinstance(e.get("frame", 0), int) and 0 <= e.get("frame", 0) < num_frames
            and isinstance(e.get("type", ""), str) for e in events):
        raise InputError(f"{where}: 'events' must be a list of objects with a frame number and a type")
    return events


def summary_timings(summary: dict, where: Path) -> Dict[str, float]:
    """summary.json's ``timings``, checked to be a mapping."""
    if not isinstance(summary.get("timings", {}), dict):
        raise InputError(f"{where}: 'timings' must be a mapping")
    return dict(summary.get("timings", {}))


def summary_params(summary: dict, where: Path) -> Params:
    """summary.json's ``params`` as :class:`Params` (validated)."""
    params = summary.get("params", {})
    if not isinstance(params, dict):
        raise InputError(f"{where}: 'params' must be a mapping")
    try:
        params = Params.from_dict(params)
    except InputError as exc:
        raise InputError(f"{where}: {exc}") from None
    return params


def summary_input_options(summary: dict, where: Path) -> Dict[str, object]:
    """summary.json's ``input_options``, checked: ``mesh`` (a path) and ``fps`` (a positive number)."""
    options = summary.get("input_options", {})
    ok = isinstance(options, dict) and set(options) <= {"mesh", "fps"}
    ok = ok and isinstance(options.get("mesh", ""), str)
    ok = ok and (options.get("fps") is None or (isinstance(options["fps"], (int, float)) and options["fps"] > 0))
    if not ok:
        raise InputError(f"{where}: 'input_options' must be a mapping of 'mesh' (a path) and 'fps' (a positive number)")
    return dict(options)
