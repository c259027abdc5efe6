"""Plots of a segmentation over time: cluster count with split/merge events, each
cluster's residual rigid error, and the FAE per frame against a ground truth.

:func:`plot_data` gathers the numbers (plain lists, JSON-ready: the HTML viewer draws
the same plots from them); :func:`save_plots` writes them as PNG with matplotlib.

Examples
--------
>>> import rigidseg
>>> from rigidseg.viz.plots import plot_data
>>> from rigidseg.datasets.synthetic import two_boxes
>>> V, F, parts = two_boxes(num_frames=6)
>>> data = plot_data(rigidseg.segment(V, faces=F), truth=parts)
>>> len(data["num_clusters"]), len(data["fae"])
(6, 6)
"""
from __future__ import annotations

from pathlib import Path
from typing import Dict, List, Optional, Union

import numpy as np

from ..errors import InputError
from ..colors import cluster_colors

#: More residual series than this: grey lines, the HIGHLIGHTED largest in colour.
LEGEND_MAX = 12
HIGHLIGHTED = 6


def truth_labels(seg, truth) -> np.ndarray:
    """The ground truth of every frame of ``seg``, ``(frames, V)``.

    ``truth`` is a ``(V,)`` or ``(frames, V)`` label array, or a ``truth.npz`` written by
    ``rigidseg animate`` (its global labels for a global result, else its per-frame
    labels, frames matched by name).
    """
    if isinstance(truth, (str, Path)):
        from ..evaluation.truth import truth_frame_indices, load_truth

        data = load_truth(truth)
        idx = truth_frame_indices(seg.keys, data, truth)
        if seg.mode == "global":
            labels = np.broadcast_to(data["global_labels"], (len(seg), data["global_labels"].shape[0]))
        else:
            labels = data["tv_labels"][idx]
        where = str(truth)
    else:
        labels = np.asarray(truth)
        if labels.ndim == 1:
            labels = np.broadcast_to(labels, (len(seg), labels.shape[0]))
        where = "truth"
    if labels.ndim != 2 or labels.shape[0] != len(seg):
        raise InputError(f"{where}: should have shape (V,) or ({len(seg)}, V), shape is {labels.shape}")
    for k, lab in enumerate(seg.labels):
        if lab.shape[0] != labels.shape[1]:
            raise InputError(f"{where}: {labels.shape[1]} labels per frame, frame {seg.keys[k]} has "
                             f"{lab.shape[0]} vertices")
    return labels


def plot_data(seg, truth=None) -> Dict[str, object]:
    """The plotted numbers of a segmentation.

    Returns
    -------
    dict
        ``keys``; ``num_clusters`` per frame; ``events`` (``frame``, ``type``, ``cluster``
        of every split and merge); ``residual_ids`` and ``residuals`` (per cluster, its
        residual per frame, None where it does not exist or on the last frame);
        ``colors`` (hex colour per cluster id, as in the meshes); ``fae`` per frame
        (None without ``truth``).
    """
    ids = sorted({int(c) for m in seg.motions for c in m.cluster_ids})
    pos = {c: i for i, c in enumerate(ids)}
    residuals: List[List[Optional[float]]] = [[None] * len(seg) for _ in ids]
    for k, m in enumerate(seg.motions):
        if m.residual is None:
            continue
        for c, r in zip(m.cluster_ids, m.residual):
            residuals[pos[int(c)]][k] = float(r) if np.isfinite(r) else None
    colors = cluster_colors(np.array(ids, dtype=np.int64)) if ids else np.zeros((0, 3), np.uint8)
    events = [{"frame": int(e.get("frame", 0)), "type": str(e.get("type", "")), "cluster": e.get("cluster")}
              for e in seg.events]
    fae = None
    if truth is not None:
        from ..evaluation import frame_assignment_error

        t = truth_labels(seg, truth)
        fae = [float(frame_assignment_error(np.asarray(l, dtype=np.int64), np.asarray(t[k], dtype=np.int64)))
               for k, l in enumerate(seg.labels)]
    return {
        "keys": list(seg.keys),
        "num_clusters": [int(c) for c in seg.num_clusters],
        "events": events,
        "residual_ids": ids,
        "residuals": residuals,
        "colors": ["#%02x%02x%02x" % tuple(int(x) for x in c) for c in colors],
        "fae": fae,
    }


def highlighted(series: List[np.ndarray]) -> List[int]:
    """The residual series drawn in colour with a legend: all of them up to
    ``LEGEND_MAX``, else the ``HIGHLIGHTED`` with the largest peaks (the others grey)."""
    if len(series) <= LEGEND_MAX:
        return list(range(len(series)))
    peaks = [float(np.nanmax(y)) if np.isfinite(y).any() else -np.inf for y in series]
    return [int(i) for i in np.argsort(peaks, kind="stable")[::-1][:HIGHLIGHTED]]


def _pyplot():
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:  # pragma: no cover - the plot extra installs it
        raise InputError("PNG plots need matplotlib: pip install 'rigidseg[plot]'") from None
    return plt


def save_plots(seg, out_dir: Union[str, Path], truth=None, dpi: int = 120) -> List[Path]:
    """Write ``clusters.png``, ``residuals.png`` (and ``fae.png`` with ``truth``) into
    ``out_dir``; returns the paths."""
    from ..atomic import atomic_file

    plt = _pyplot()
    data = plot_data(seg, truth)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    frames = np.arange(len(seg))
    written = []

    def save(fig, name):
        path = out_dir / name
        with atomic_file(path) as fh:
            fig.savefig(fh, format="png", dpi=dpi)
        plt.close(fig)
        written.append(path)

    fig, ax = plt.subplots(figsize=(7, 3.2), layout="constrained")
    ax.step(frames, data["num_clusters"], where="post", color="#333333", lw=1.5, label="clusters")
    for kind, marker, color in (("split", "^", "#d62728"), ("merge", "v", "#1f77b4")):
        ev = [e["frame"] for e in data["events"] if e["type"] == kind]
        if ev:
            y = [data["num_clusters"][min(f, len(seg) - 1)] for f in ev]
            ax.scatter(ev, y, marker=marker, color=color, s=40, zorder=3, label=f"{kind} ({len(ev)})")
    ax.set_xlabel("frame")
    ax.set_ylabel("clusters")
    ax.set_title(f"clusters over time ({seg.mode})")
    ax.legend(loc="best", fontsize=8)
    ax.grid(alpha=0.3)
    save(fig, "clusters.png")

    fig, ax = plt.subplots(figsize=(7, 3.2), layout="constrained")
    ys = [np.array([np.nan if r is None else r for r in series], dtype=float) for series in data["residuals"]]
    many = len(ys) > LEGEND_MAX
    shown = set(highlighted(ys))
    for i, (cid, y, color) in enumerate(zip(data["residual_ids"], ys, data["colors"])):
        if i in shown:
            ax.plot(frames, y, color=color, lw=1.3, label=f"{cid}", zorder=3)
        else:
            ax.plot(frames, y, color="#d0d0d0", lw=0.8, zorder=1)
    ax.set_xlabel("frame")
    ax.set_ylabel("residual (model units)")
    ax.set_title("residual rigid error of each cluster (to the next frame)")
    if ys:
        title = f"largest {HIGHLIGHTED} of {len(ys)}" if many else "cluster"
        ax.legend(title=title, fontsize=7, ncol=2, loc="upper right")
    ax.grid(alpha=0.3)
    save(fig, "residuals.png")

    if data["fae"] is not None:
        fig, ax = plt.subplots(figsize=(7, 3.2), layout="constrained")
        ax.plot(frames, 100 * np.array(data["fae"]), color="#9467bd", lw=1.5)
        ax.set_xlabel("frame")
        ax.set_ylabel("FAE (%)")
        ax.set_ylim(bottom=0)
        ax.set_title(f"frame assignment error (mean {100 * np.mean(data['fae']):.2f}%)")
        ax.grid(alpha=0.3)
        save(fig, "fae.png")
    return written
