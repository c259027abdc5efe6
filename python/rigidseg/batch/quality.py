"""The index's measures of one result: cluster counts, and its quality (FAE/VAE/ARI
against a truth, ERMS for global segmentations of dynamic meshes)."""
from __future__ import annotations

from pathlib import Path
from typing import Dict, Optional

import numpy as np

from ..errors import InputError

#: Frames per chunk of the streamed ERMS (bounds the frames held in memory).
_ERMS_CHUNK = 16


def cluster_counts(num_clusters) -> Dict[str, float]:
    """``clusters_min``, ``clusters_median``, ``clusters_max`` over the frames."""
    counts = np.asarray(num_clusters)
    return {"clusters_min": int(counts.min()), "clusters_median": float(np.median(counts)),
            "clusters_max": int(counts.max())}


def load_truth_for(path: Optional[str], auto: bool) -> Optional[dict]:
    """The arrays of a ``truth.npz``; None without one, or when a truth found beside the
    frames (``auto``) is not one of ``rigidseg animate``'s."""
    from ..evaluation.truth import load_truth

    if not path:
        return None
    if auto:
        try:
            with np.load(path, allow_pickle=False) as z:
                if not {"global_labels", "tv_labels"} <= set(z.files):
                    return None
        except (OSError, ValueError):
            return None
    return load_truth(path)


def truth_scores(seg, truth: dict, truth_path: str) -> Dict[str, float]:
    """``fae_mean``, ``fae_worst``, ``vae``, ``ari`` of ``seg`` against ``truth``
    (:func:`rigidseg.evaluation.score`; frames matched by name, else by position)."""
    from ..evaluation import score

    n_truth = truth["tv_labels"].shape[0]
    names = [str(k) for k in truth["keys"]] if "keys" in truth else []
    index = {k: i for i, k in enumerate(names)}
    if names and all(k in index for k in seg.keys):
        picks = [index[k] for k in seg.keys]
    elif len(seg.keys) == n_truth:
        picks = list(range(n_truth))
    else:
        raise InputError(f"{truth_path}: the truth has {n_truth} frames, the result {len(seg.keys)} "
                         "whose names are not the truth's frame names")
    n = truth["global_labels"].shape[0]
    for key, labels in zip(seg.keys, seg.labels):
        if labels.shape != (n,):
            raise InputError(f"{truth_path}: the truth has {n} vertices, frame {key} of the result {labels.shape[0]}")
    mode = "global" if seg.mode == "global" else "time-varying"
    s = score(np.stack(seg.labels).astype(np.int64), mode, truth["global_labels"], truth["tv_labels"][picks])
    return {"fae_mean": s["fae_mean"], "fae_worst": s["fae_worst"], "vae": s["vae_mean"], "ari": s["ari_mean"]}


def streamed_erms(seg, frames) -> Optional[float]:
    """ERMS (:func:`rigidseg.evaluation.rigid_reconstruction_error`) of a global
    segmentation of a dynamic mesh, reading ``_ERMS_CHUNK`` frames at a time; None in
    time-varying mode or when the vertex count changes.

    Each chunk is scored with frame 0 in front of it (frame 0 reconstructs itself
    exactly, and fixes the bounding-box diagonal), and the chunks' squared sums add up.
    """
    from ..evaluation import rigid_reconstruction_error

    if seg.mode != "global" or len({int(l.shape[0]) for l in seg.labels}) != 1:
        return None
    labels = seg.labels[0]
    first = frames.read(0)[0]
    n, total, diag = first.shape[0], 0.0, float(np.linalg.norm(first.max(axis=0) - first.min(axis=0)))
    if diag == 0:
        return None
    for start in range(1, len(frames), _ERMS_CHUNK):
        chunk = [first] + [frames.read(i)[0] for i in range(start, min(start + _ERMS_CHUNK, len(frames)))]
        e = rigid_reconstruction_error(np.stack(chunk), labels)
        total += (e * diag / 1000.0) ** 2 * 3.0 * len(chunk) * n
    return 1000.0 * float(np.sqrt(total / (3.0 * len(frames) * n))) / diag


def measures(seg, frames, truth_path: Optional[str], truth_auto: bool) -> Dict[str, object]:
    """Every measure of the index for one result (absent ones are None)."""
    row: Dict[str, object] = {"frames": len(seg), "vertices": int(seg.labels[0].shape[0]),
                              "sequence": seg.sequence, "mode": seg.mode, **cluster_counts(seg.num_clusters),
                              "fae_mean": None, "fae_worst": None, "vae": None, "ari": None}
    truth = load_truth_for(truth_path, truth_auto)
    if truth is not None:
        row.update(truth_scores(seg, truth, str(truth_path)))
    row["truth"] = str(Path(truth_path)) if truth is not None else None
    row["erms"] = streamed_erms(seg, frames)
    return row
