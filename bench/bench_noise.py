"""Measurement noise: the same animations with independent Gaussian noise on every vertex.

Every dataset of ``bench_invariance.py`` (the built-in figures; with the shared data the
smooth cylinder and wolf, horse-gallop and the rigid wolf's x2 copy) and pdance is
segmented as given and with noise of standard deviation ``sigma`` mean edge lengths (of frame 0) added to
every coordinate of every frame, one fixed random draw per dataset and ``sigma``. The
table gives, per dataset, mode and ``sigma``, the noise level the data shows (the median
one-ring fit residual, :func:`fit_residual`), the cluster count and the FAE against the
truth where there is one (the global truth in both modes, as ``bench_invariance.py``
scores), with JSON. Captures and exporters that round coordinates add such noise; a
segmentation of the motion should degrade with it gradually, not collapse.

    python bench/bench_noise.py                                   # every dataset, global mode
    python bench/bench_noise.py --only wolf --sigmas 0,0.01,0.02 --params '{"fit_rings": 2}'
"""
from __future__ import annotations

import argparse
import json
import os
import pathlib
import sys
import time
import zlib

import numpy as np

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from bench_common import machine_info, write_json  # noqa: E402
from bench_invariance import datasets  # noqa: E402


def noisy(frames, faces, sigma: float, seed: int):
    """``frames`` with N(0, (sigma * frame 0's mean edge)^2) added to every coordinate."""
    from rigidseg.datasets.remesh import mean_edge_length

    if sigma == 0.0:
        return [np.asarray(v, dtype=np.float64) for v in frames]
    edge = mean_edge_length(np.asarray(frames[0]), np.asarray(faces[0] if isinstance(faces, list) else faces))
    rng = np.random.default_rng(seed)
    return [np.asarray(v, dtype=np.float64) + sigma * edge * rng.standard_normal(np.shape(v)) for v in frames]


def fit_residual(frames, faces) -> float:
    """Median over vertices of the one-ring rigid fits' rms residual from frame 0 to five
    frames spread over the sequence, in mean edges of frame 0: the noise level the data
    shows (about 2.1 sigma for added noise), soft deformation included."""
    from rigidseg import _core
    from rigidseg.datasets.remesh import mean_edge_length

    F = np.ascontiguousarray(faces[0] if isinstance(faces, list) else faces, dtype=np.int32)
    V0 = np.ascontiguousarray(frames[0], dtype=np.float64)
    ks = np.unique(np.linspace(1, len(frames) - 1, 5).astype(int))
    targets = np.ascontiguousarray(np.concatenate([frames[k] for k in ks]), dtype=np.float64)
    _, rms = _core.fit_vertex_motions(_core.MeshTopology(F, len(V0), 1), V0, targets)
    return float(np.median(rms)) / mean_edge_length(V0, F)


def noise_datasets(data, only):
    """``bench_invariance.py``'s datasets, and with the shared data the captured pdance (no
    truth: its capture noise and cloth are what a real performance brings)."""
    yield from datasets(data, only, False)
    if data is not None and (not only or any(o in "pdance" for o in only)):
        from rigidseg.io import load_sequence

        seq = load_sequence(str(data / "pdance"))
        yield "pdance", [seq.read(i)[0] for i in range(len(seq))], seq.read(0)[1], None


def main(argv=None) -> int:
    import rigidseg
    from rigidseg.evaluation import frame_assignment_error

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default=os.environ.get("RIGIDSEG_DATA", str(HERE.parent.parent / "shared" / "data")))
    ap.add_argument("--only", action="append", help="datasets whose name contains this (repeatable)")
    ap.add_argument("--modes", default="global")
    ap.add_argument("--sigmas", default="0,0.005,0.01,0.02,0.05,0.1",
                    help="comma-separated noise levels, in mean edge lengths of frame 0")
    ap.add_argument("--params", default="{}", help="JSON Params overrides")
    ap.add_argument("--json", default=str(HERE / "results" / "noise.json"))
    args = ap.parse_args(argv)
    data = pathlib.Path(args.data) if pathlib.Path(args.data).is_dir() else None
    overrides = json.loads(args.params)
    sigmas = [float(s) for s in args.sigmas.split(",")]
    rows = []
    print(f"{'dataset':20s} {'mode':13s} {'sigma':>6s} {'residual':>8s} {'K':>7s} {'FAE':>7s} {'s':>6s}")
    for name, frames, faces, truth in noise_datasets(data, args.only):
        for mode in args.modes.split(","):
            for s, sigma in enumerate(sigmas):
                moved = noisy(frames, faces, sigma, seed=zlib.crc32(name.encode()) + s)  # same draw with any --only
                residual = fit_residual(moved, faces)
                t0 = time.perf_counter()
                seg = rigidseg.segment(np.stack(moved), faces=faces, mode=mode, **overrides)
                seconds = time.perf_counter() - t0
                fae = (float(np.mean([frame_assignment_error(np.asarray(l), truth) for l in seg.labels]))
                       if truth is not None else None)
                k = f"{min(seg.num_clusters)}-{max(seg.num_clusters)}"
                rows.append({"dataset": name, "mode": mode, "sigma_edges": sigma, "fit_residual_edges": residual,
                             "clusters": k, "fae": fae, "seconds": seconds})
                print(f"{name:20s} {mode:13s} {sigma:6.3f} {residual:8.4f} {k:>7s} "
                      f"{'-' if fae is None else f'{100 * fae:5.1f}%':>7s} {seconds:6.1f}", flush=True)
    out = {"machine": machine_info(), "params": overrides, "sigmas_in_mean_edges": sigmas, "rows": rows}
    print(f"\nwritten {write_json(args.json, out)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
