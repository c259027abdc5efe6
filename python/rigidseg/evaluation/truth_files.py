"""Ground-truth files: ``truth.npz`` as ``rigidseg animate`` writes it, checked on reading,
and the truth's frame of each frame of a result."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import InputError

__all__ = ["load_truth", "truth_frame_indices"]


def load_truth(path):
    """Arrays of a truth.npz file, checked; raises InputError naming the file."""
    from ..io import NpzArchive

    path = Path(path)
    with NpzArchive(path) as z:
        data = {k: z[k] for k in z.files}
    for key in ("global_labels", "tv_labels"):
        if key not in data:
            raise InputError(f"{path}: no '{key}' array (write it with 'rigidseg animate')")
    g, tv = data["global_labels"], data["tv_labels"]
    if g.ndim != 1 or tv.ndim != 2 or tv.shape[1] != g.shape[0]:
        raise InputError(f"{path}: global_labels must be (vertices,) and tv_labels (frames, vertices), "
                         f"shapes are {g.shape} and {tv.shape}")
    for key in ("global_labels", "tv_labels", "oracle_global", "oracle_tv"):
        if key in data and not np.issubdtype(data[key].dtype, np.integer):
            raise InputError(f"{path}: '{key}' must hold integer labels, dtype is {data[key].dtype}")
    if "oracle_global" in data and data["oracle_global"].shape != g.shape:
        raise InputError(f"{path}: oracle_global should have shape {g.shape}, shape is {data['oracle_global'].shape}")
    if "oracle_tv" in data and data["oracle_tv"].shape != tv.shape:
        raise InputError(f"{path}: oracle_tv should have shape {tv.shape}, shape is {data['oracle_tv'].shape}")
    return data


def truth_frame_indices(seg_keys, truth, truth_path):
    """The truth's frame of each of ``seg_keys``: by the names in ``truth["keys"]``, else
    in order when the counts agree; raises InputError naming ``truth_path``."""
    n_truth = truth["tv_labels"].shape[0]
    if "keys" in truth:
        names = [str(k) for k in truth["keys"]]
        index = {k: i for i, k in enumerate(names)}
        if all(k in index for k in seg_keys):
            return [index[k] for k in seg_keys]
    if len(seg_keys) == n_truth:
        return list(range(n_truth))
    raise InputError(f"{truth_path}: the truth has {n_truth} frames, the result {len(seg_keys)} "
                     "whose names are not the truth's frame names")
