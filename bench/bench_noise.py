"""Measurement noise: the same animations with independent Gaussian noise on every vertex.

Every dataset of ``bench_invariance.py`` (the built-in figures; with the shared data the
smooth cylinder and wolf, horse-gallop and the rigid wolf's x2 copy) and pdance is
segmented as given and with noise of standard deviation ``sigma`` mean edge lengths (of frame 0) added to
every coordinate of every frame, one fixed random draw per dataset and ``sigma``. The
table gives, per dataset, mode and ``sigma``, the noise level the data shows
(:func:`rigidseg.dynamic.noise.vertex_noise`, in mean edges: about ``sigma`` for added
noise), that estimate in the model's units over the added noise's variance (``var``: the
precision of what the whole-sequence split test subtracts), the cluster count, the FAE against the
truth where there is one (the global truth in both modes, as ``bench_invariance.py``
scores) and the retry step that gave the result, with JSON. Captures and exporters that
round coordinates add such noise; a segmentation of the motion should degrade with it
gradually, not collapse.

A second table gives the retry's cost where it can find nothing: soft tubes with no
rigid parts (:func:`soft_tubes`), without noise and under the noise of ``TUBE_SIGMAS``
(where the retry's wider fits run, and where they reach past two rings more), timed
with the retry and without it (``retry_eigengap_threshold`` 0) in the same run, median
of ``--repeats``.

    python bench/bench_noise.py                                   # every dataset, global mode
    python bench/bench_noise.py --only wolf --sigmas 0,0.01,0.02 --params '{"fit_rings": 2}'
"""
from __future__ import annotations

import argparse
import itertools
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


def soft_tubes(num_frames: int = 30):
    """Open tubes (2,400 vertices) with no rigid parts (:func:`rigidseg.datasets.synthetic.soft_tube`):
    one bends into an arc of growing curvature, one bulges with a travelling wave. Yields
    (name, frames, faces)."""
    from rigidseg.datasets.synthetic import soft_tube

    yield ("soft tube, bending", *soft_tube(num_frames, "bend"))
    yield ("soft tube, wave", *soft_tube(num_frames, "wave"))


#: noise levels of the soft tubes' cost table: none, and where the retry's wider fits run
#: (from NOISELESS) and reach past two rings more (from about 0.035 mean edges)
TUBE_SIGMAS = (0.0, 0.02, 0.05, 0.1)


def retry_cost(modes, repeats: int):
    """Rows of the soft tubes' cost with and without the retry, at each of ``TUBE_SIGMAS``."""
    import rigidseg

    rows = []
    print(f"\n{'soft, no parts':20s} {'mode':13s} {'sigma':>6s} {'K':>3s} {'s retry':>8s} {'s off':>7s} "
          f"{'ratio':>6s}  retry")
    for (name, clean, faces), sigma, mode in itertools.product(soft_tubes(), TUBE_SIGMAS, modes):
        frames = np.stack(noisy(clean, faces, sigma, seed=zlib.crc32(name.encode()) + int(round(1000 * sigma))))
        times, segs = {}, {}
        for label, kw in (("retry", {}), ("off", {"retry_eigengap_threshold": 0.0})):
            spent = []
            for _ in range(repeats):
                t0 = time.perf_counter()
                segs[label] = rigidseg.segment(frames, faces=faces, mode=mode, **kw)
                spent.append(time.perf_counter() - t0)
            times[label] = float(np.median(spent))
        seg = segs["retry"]
        rows.append({"dataset": name, "mode": mode, "sigma_edges": sigma, "clusters": int(max(seg.num_clusters)),
                     "seconds_retry": times["retry"], "seconds_off": times["off"],
                     "ratio": times["retry"] / times["off"], "retry": retry_used(seg)})
        print(f"{name:20s} {mode:13s} {sigma:6.3f} {max(seg.num_clusters):3d} {times['retry']:8.2f} "
              f"{times['off']:7.2f} {times['retry'] / times['off']:5.1f}x  {retry_used(seg) or '-'}", flush=True)
    return rows


def retry_used(seg) -> str:
    """The retry's parameter change that gave the result ("" when the first run was kept)."""
    for event in seg.events:
        if event.get("type") == "retry":
            return " ".join(f"{k}={v}" for k, v in event.items() if k not in ("frame", "key", "type", "reason"))
    return ""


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
    from rigidseg.datasets.remesh import mean_edge_length
    from rigidseg.dynamic.noise import vertex_noise
    from rigidseg.evaluation import frame_assignment_error

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default=os.environ.get("RIGIDSEG_DATA", str(HERE.parent.parent / "shared" / "data")))
    ap.add_argument("--only", action="append", help="datasets whose name contains this (repeatable)")
    ap.add_argument("--modes", default="global")
    ap.add_argument("--sigmas", default="0,0.005,0.01,0.02,0.05,0.1",
                    help="comma-separated noise levels, in mean edge lengths of frame 0; each level's draw "
                         "is seeded by its place in this list, so runs compare draw for draw with the same list")
    ap.add_argument("--params", default="{}", help="JSON Params overrides")
    ap.add_argument("--repeats", type=int, default=3, help="timed runs per soft tube (0: no cost table)")
    ap.add_argument("--json", default=str(HERE / "results" / "noise.json"))
    args = ap.parse_args(argv)
    data = pathlib.Path(args.data) if pathlib.Path(args.data).is_dir() else None
    overrides = json.loads(args.params)
    sigmas = [float(s) for s in args.sigmas.split(",")]
    rows = []
    print(f"{'dataset':20s} {'mode':13s} {'sigma':>6s} {'noise':>8s} {'var':>6s} {'K':>7s} {'FAE':>7s} {'s':>6s}  retry")
    for name, frames, faces, truth in noise_datasets(data, args.only):
        first_faces = np.asarray(faces[0] if isinstance(faces, list) else faces)
        edge = mean_edge_length(np.asarray(frames[0]), first_faces)
        for mode in args.modes.split(","):
            for s, sigma in enumerate(sigmas):
                moved = noisy(frames, faces, sigma, seed=zlib.crc32(name.encode()) + s)  # same draw with any --only
                noise = vertex_noise(rigidseg.load_sequence(np.stack(moved), faces=faces))
                # the estimate in model units (what the split test subtracts) over the added variance
                variance = ((noise * mean_edge_length(moved[0], first_faces) / (sigma * edge)) ** 2
                            if sigma > 0 else float("nan"))
                t0 = time.perf_counter()
                seg = rigidseg.segment(np.stack(moved), faces=faces, mode=mode, **overrides)
                seconds = time.perf_counter() - t0
                fae = (float(np.mean([frame_assignment_error(np.asarray(l), truth) for l in seg.labels]))
                       if truth is not None else None)
                k = f"{min(seg.num_clusters)}-{max(seg.num_clusters)}"
                retry = retry_used(seg)
                rows.append({"dataset": name, "mode": mode, "sigma_edges": sigma, "noise_estimate_edges": noise,
                             "variance_read_over_added": variance, "clusters": k, "fae": fae, "seconds": seconds,
                             "retry": retry})
                print(f"{name:20s} {mode:13s} {sigma:6.3f} {noise:8.4f} {variance:6.3f} {k:>7s} "
                      f"{'-' if fae is None else f'{100 * fae:5.1f}%':>7s} {seconds:6.1f}  {retry or '-'}", flush=True)
    soft = retry_cost(args.modes.split(","), args.repeats) if args.repeats > 0 else []
    out = {"machine": machine_info(), "params": overrides, "sigmas_in_mean_edges": sigmas, "rows": rows,
           "retry_cost": soft}
    print(f"\nwritten {write_json(args.json, out)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
