"""Soak: a long, lazily generated sequence through time-varying mode, with the peak
memory measured at 100 and at 1,000 frames: it must not grow with the length.

The sequence is the procedural articulated figure (``rigidseg.datasets.synthetic``) at about 15k
vertices, each frame computed when it is read (a :class:`rigidseg.MeshSequence`, never
held whole in memory); the result is written with ``Segmentation.save``. Each run is a
child process of its own, so its peak resident memory (``VmHWM``) is its own.

    python bench/bench_soak.py                       # 100 and 1,000 frames, both methods
    python bench/bench_soak.py --frames 50,200 --vertices 4000 --json bench/results/soak.json
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_common import machine_info, write_json  # noqa: E402

CHILD = r"""
import json, sys, time
import numpy as np
import rigidseg
from rigidseg.io import MeshSequence
from rigidseg import synthetic


class LazyFigure(MeshSequence):
    # the figure of synthetic.articulated_figure, each frame posed when read
    def __init__(self, num_vertices, num_frames, seed=0):
        parts = synthetic._PARTS
        area = sum((x1 - x0) * (y1 - y0) for _, _, (x0, x1, y0, y1), _ in parts)
        rest, self.faces, self.parts = synthetic._slab_mesh(float(np.sqrt(2 * area / num_vertices)))
        rng = np.random.default_rng(seed)
        self.params = np.stack([rng.uniform(0.35, 0.7, len(parts)) * rng.choice([-1, 1], len(parts)),
                                rng.uniform(0.2, 0.5, len(parts)), rng.uniform(0.25, 0.45, len(parts)),
                                rng.uniform(0, 2 * np.pi, len(parts))], axis=1)
        self.params[0, :2] *= 0.3
        self.weights = synthetic._blend_weights(rest, self.parts, 0.1)
        self.homog = np.concatenate([rest, np.ones((len(rest), 1))], axis=1)
        self.keys = [f"frame_{i:05d}" for i in range(num_frames)]
        self.source = f"<lazy figure, {len(rest)} vertices>"

    def read(self, index):
        world = synthetic._pose(float(index), self.params)
        moved = np.einsum("pij,vj->pvi", world[:, :3, :], self.homog)
        return np.einsum("vp,pvi->vi", self.weights, moved), self.faces


def peak_kb():
    return next(int(l.split()[1]) for l in open("/proc/self/status") if l.startswith("VmHWM:"))


vertices, frames, method, out = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3], sys.argv[4]
seq = LazyFigure(vertices, frames)
started = time.perf_counter()
seg = rigidseg.segment(seq, mode="time-varying", time_varying_method=method)
computed = time.perf_counter() - started
seg.save(out)
print(json.dumps({"vertices": int(len(seq.faces) and seq.read(0)[0].shape[0]), "frames": frames, "method": method,
                  "seconds": round(time.perf_counter() - started, 2), "compute_seconds": round(computed, 2),
                  "clusters": [int(min(seg.num_clusters)), int(max(seg.num_clusters))],
                  "events": len(seg.events), "peak_rss_mb": round(peak_kb() / 1024, 1)}))
"""


def run(vertices: int, frames: int, method: str) -> dict:
    with tempfile.TemporaryDirectory(prefix="rigidseg-soak-") as tmp:
        r = subprocess.run([sys.executable, "-c", CHILD, str(vertices), str(frames), method, str(Path(tmp) / "r")],
                           capture_output=True, text=True)
        if r.returncode != 0:
            raise SystemExit(f"soak run failed ({frames} frames, {method}):\n{r.stderr[-3000:]}")
        row = json.loads(r.stdout.strip().splitlines()[-1])
        row["labels_mb"] = round(sum(f.stat().st_size for f in (Path(tmp) / "r").iterdir()) / 2 ** 20, 1)
        return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", default="100,1000", help="frame counts, the first is the reference (default 100,1000)")
    ap.add_argument("--vertices", type=int, default=15000)
    ap.add_argument("--methods", default="global-merge,stream")
    ap.add_argument("--json", help="write the rows here")
    args = ap.parse_args()
    counts = [int(x) for x in args.frames.split(",")]
    print(json.dumps(machine_info()))
    rows = []
    print(f"{'method':<13} {'frames':>6} {'vertices':>8} {'seconds':>8} {'frames/s':>8} {'clusters':>9} "
          f"{'peak RSS MB':>11} {'vs first':>8} {'result MB':>9}")
    for method in args.methods.split(","):
        first = None
        for n in counts:
            row = run(args.vertices, n, method)
            first = first or row["peak_rss_mb"]
            row["rss_vs_first"] = round(row["peak_rss_mb"] / first, 3)
            rows.append(row)
            print(f"{method:<13} {n:>6} {row['vertices']:>8} {row['seconds']:>8.1f} {n / row['seconds']:>8.1f} "
                  f"{'-'.join(map(str, row['clusters'])):>9} {row['peak_rss_mb']:>11.1f} {row['rss_vs_first']:>8.3f} "
                  f"{row['labels_mb']:>9.1f}", flush=True)
    if args.json:
        write_json(args.json, {"machine": machine_info(), "rows": rows})


if __name__ == "__main__":
    main()
