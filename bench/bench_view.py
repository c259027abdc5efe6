"""The viewer page: its size and its frame rate in headless Chromium, WebGL against the
2D-canvas renderer it replaced (``canvas_view_baseline.py``), in the same run.

Workloads: a synthetic 15k-vertex, 200-frame result shown without decimation (the
articulated figure, labelled by its parts, with each part's fitted motions), and, with
``--data``, the horse-gallop global result (segmented first). Each page is played by
moving its frame slider once per ``requestAnimationFrame`` for ``--seconds``
(``tests/chromium.py``'s PLAY_FPS); the two pages alternate ``--repeats`` times in one
browser and the table gives the medians and the ratio.

    python bench/bench_view.py                                    # synthetic only
    python bench/bench_view.py --data ../shared/data --json bench/results/view.json
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent / "tests"))
from bench_common import machine_info, write_json  # noqa: E402


def synthetic_result(num_vertices: int, num_frames: int):
    """A global result of the articulated figure labelled by its parts, with each part's
    fitted motion to the next frame (no segmentation run: the viewer is measured)."""
    import rigidseg
    from rigidseg.dynamic.stages import global_motions
    from rigidseg.params import Params
    from rigidseg.segmentation import Segmentation
    from rigidseg.datasets.synthetic import articulated_figure

    fig = articulated_figure(num_vertices=num_vertices, num_frames=num_frames)
    labels = fig.parts.astype(np.int32)
    ids, T, motions = global_motions(lambda k: fig.vertices[k], num_frames, labels)
    seg = Segmentation(keys=[f"frame_{k:05d}" for k in range(num_frames)], labels=[labels] * num_frames,
                       num_clusters=[len(np.unique(labels))] * num_frames, motions=motions, events=[],
                       params=Params(), mode="global", sequence="dynamic", global_cluster_ids=ids,
                       global_transforms=T, version=rigidseg.__version__)
    return seg, rigidseg.load_sequence(fig.vertices, faces=fig.faces)


def horse_result(data: Path, scratch: Path):
    import rigidseg
    from rigidseg.io import sequence_for_result

    seg = rigidseg.segment(data / "horse-gallop", mode="global")
    return seg, sequence_for_result(seg)


def measure(name, seg, seq, scratch: Path, binary: str, seconds: float, repeats: int) -> dict:
    import canvas_view_baseline
    from chromium import PLAY_FPS, Browser
    from rigidseg.viz.view import write_view

    pages = {
        "canvas": canvas_view_baseline.write_view(seg, seq, scratch / f"{name}-canvas.html", max_faces=10**7,
                                                  max_frames=10**6),
        "webgl": write_view(seg, seq, scratch / f"{name}-webgl.html", max_faces=10**7, max_frames=10**6),
    }
    fps = {k: [] for k in pages}
    with Browser(binary) as browser:
        for _ in range(repeats):
            for kind, page in pages.items():
                browser.open(page.resolve().as_uri())
                browser.wait_ready()
                fps[kind].append(float(browser.evaluate(PLAY_FPS.replace("SECONDS", repr(float(seconds))))))
    row = {"workload": name, "frames": len(seg), "vertices": int(seg.labels[0].shape[0])}
    for kind, page in pages.items():
        row[f"{kind}_bytes"] = page.stat().st_size
        row[f"{kind}_fps"] = statistics.median(fps[kind])
        row[f"{kind}_fps_runs"] = fps[kind]
    row["size_ratio"] = row["webgl_bytes"] / row["canvas_bytes"]
    row["fps_ratio"] = row["webgl_fps"] / row["canvas_fps"]
    return row


def main() -> None:
    from chromium import find_chromium

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default=os.environ.get("RIGIDSEG_DATA"), help="shared data folder (horse-gallop)")
    ap.add_argument("--vertices", type=int, default=15000)
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", default=str(HERE / "results" / "view.json"))
    args = ap.parse_args()
    binary = find_chromium()
    if binary is None:
        sys.exit("no Chromium (Debian: apt-get install chromium)")
    rows = []
    with tempfile.TemporaryDirectory(prefix="rigidseg-bench-view-") as tmp:
        scratch = Path(tmp)
        seg, seq = synthetic_result(args.vertices, args.frames)
        rows.append(measure(f"figure-{args.vertices // 1000}k-{args.frames}", seg, seq, scratch, binary,
                            args.seconds, args.repeats))
        if args.data and (Path(args.data) / "horse-gallop").is_dir():
            seg, seq = horse_result(Path(args.data), scratch)
            rows.append(measure("horse-gallop-global", seg, seq, scratch, binary, args.seconds, args.repeats))
    info = machine_info()
    info["chromium"] = binary
    print(f"machine: {info}")
    print(f"{'workload':24} {'frames':>6} {'verts':>6} | {'canvas MB':>9} {'webgl MB':>8} {'size':>5} | "
          f"{'canvas fps':>10} {'webgl fps':>9} {'fps x':>6}")
    for r in rows:
        print(f"{r['workload']:24} {r['frames']:6d} {r['vertices']:6d} | {r['canvas_bytes'] / 1e6:9.2f} "
              f"{r['webgl_bytes'] / 1e6:8.2f} {r['size_ratio']:5.2f} | {r['canvas_fps']:10.2f} "
              f"{r['webgl_fps']:9.2f} {r['fps_ratio']:6.2f}")
    path = write_json(args.json, {"machine": info, "seconds": args.seconds, "repeats": args.repeats, "rows": rows})
    print(f"-> {path}")


if __name__ == "__main__":
    main()
