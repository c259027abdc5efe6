"""The index of a batch: one row per sequence, ``DIR/index.csv`` always and
``DIR/index.parquet`` when pyarrow is installed, both written atomically."""
from __future__ import annotations

from pathlib import Path
from typing import Dict, Iterable, List

from ..atomic import atomic_file
from ..errors import InputError
from .layout import Layout

#: Column -> pandas dtype, in the index's order.
COLUMNS: Dict[str, str] = {
    "name": "string",             # result folder DIR/NAME
    "status": "string",           # done | failed | skipped (reused from an earlier run) | pending
    "input": "string",
    "truth": "string",            # the truth.npz scored against, if any
    "collision_of": "string",     # the name taken by another sequence (this one got a suffix)
    "frames": "Int64",
    "vertices": "Int64",          # of the first frame
    "sequence": "string",         # dynamic | unconstrained
    "mode": "string",             # time-varying | global
    "clusters_min": "Int64",
    "clusters_median": "float64",
    "clusters_max": "Int64",
    "seconds": "float64",         # the task's wall time: read, segment, write, measure
    "peak_memory_mb": "float64",  # the worker process's peak resident memory during the task
    "fae_mean": "float64",        # against the truth
    "fae_worst": "float64",
    "vae": "float64",
    "ari": "float64",
    "erms": "float64",            # global mode on dynamic meshes
    "error": "string",            # one line, for a failed sequence
    "params_hash": "string",
    "worker": "string",
    "computed": "string",         # when the result was computed
    "computed_id": "string",      # one id per computation
}


def to_frame(rows: Iterable[dict]):
    """The rows as a pandas DataFrame with the index's columns and dtypes (built column
    by column: converting an object frame costs several times more, at every write)."""
    import numpy as np
    import pandas as pd

    rows = list(rows)
    data = {}
    for column, dtype in COLUMNS.items():
        values = [r.get(column) for r in rows]
        if dtype == "float64":
            data[column] = np.array([np.nan if v is None else v for v in values], dtype=np.float64)
        else:
            data[column] = pd.array(values, dtype=dtype)
    return pd.DataFrame(data)


def write_index(layout: Layout, frame) -> List[Path]:
    """Write ``index.csv`` (and ``index.parquet`` when pyarrow is importable); returns the paths."""
    layout.out.mkdir(parents=True, exist_ok=True)
    with atomic_file(layout.index_csv, "w") as fh:
        frame.to_csv(fh, index=False, lineterminator="\n")
    written = [layout.index_csv]
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        layout.index_parquet.unlink(missing_ok=True)  # a stale copy must not outlive the CSV
        return written
    with atomic_file(layout.index_parquet, "wb") as fh:
        frame.to_parquet(fh, index=False)
    return written + [layout.index_parquet]


def read_index(out):
    """The index of the batch folder ``out`` as a DataFrame (read from the CSV, which is
    always written)."""
    import pandas as pd

    layout = Layout(Path(out))
    if not layout.index_csv.is_file():
        raise InputError(f"{out}: no index.csv: not the output folder of 'rigidseg batch'")
    try:
        frame = pd.read_csv(layout.index_csv, dtype={c: t for c, t in COLUMNS.items() if t == "string"})
    except (OSError, ValueError) as exc:
        raise InputError(f"{layout.index_csv}: not a readable index ({exc})") from None
    missing = [c for c in ("name", "status") if c not in frame.columns]
    if missing:
        raise InputError(f"{layout.index_csv}: no {', '.join(missing)} column: not a rigidseg batch index")
    for c in COLUMNS:
        if c not in frame.columns:
            frame[c] = None
    return frame[list(COLUMNS)].astype(COLUMNS)
