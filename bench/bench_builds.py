"""Two builds of rigidseg on the same cases, alternated: is a change faster, and does it
leave the labels alone?

On a shared, noisy machine the wall time of one run says little, and the bench's peer
(Dem Bones) cannot tell two builds of rigidseg apart. This bench runs each case in a
fresh process per build, alternating the builds within every repeat, and reports the
median wall and CPU seconds (user + system of the process, which a neighbour's load
disturbs less than wall time), their ratio, and whether the two builds' labels are
identical.

Cases (default parameters, both modes): horse-gallop and pdance from the shared data,
pdance re-triangulated at 15,500 vertices (``bench_speed.py``'s ``pdance-15k``, made
once by this process and read by both builds) and the procedural figure at 15k
vertices (200 frames, seed 0).

The other build is a directory holding an installed ``rigidseg`` (``--against``);
``--build REV DIR`` makes one from a git revision of this repository:

    python bench/bench_builds.py --build a875acd /tmp/rigidseg-a875acd
    python bench/bench_builds.py --against /tmp/rigidseg-a875acd --repeats 3 --json bench/results/builds.json

``--busy N`` runs N processes that each keep a core busy for the whole bench: a
neighbour's load, under which a build's idle threads (OpenMP's waiting policy) show.
"""
from __future__ import annotations

import argparse
import contextlib
import hashlib
import json
import os
import pathlib
import resource
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from bench_common import machine_info, write_json  # noqa: E402

NAMES = ("horse-gallop", "pdance", "pdance-15k", "figure-15k")
CASES = [(name, mode) for name in NAMES for mode in ("time-varying", "global")]


def load_case(name: str, data: pathlib.Path):
    """(vertices (F, n, 3), faces) of one case (pdance-15k: ``data`` is the file
    :func:`made_cases` wrote)."""
    if name == "pdance-15k":
        with np.load(data) as saved:
            return saved["vertices"], saved["faces"]
    if name == "figure-15k":
        from rigidseg.datasets.synthetic import articulated_figure

        fig = articulated_figure(num_vertices=15000, num_frames=200, seed=0)
        return fig.vertices, fig.faces
    from bench_quality import read_horse

    return read_horse(data / name)


def child(name: str, mode: str, data: str) -> None:
    """One timed segmentation in this process; prints one JSON line."""
    import rigidseg

    V, F = load_case(name, pathlib.Path(data))

    def cpu() -> float:
        r = resource.getrusage(resource.RUSAGE_SELF)
        return r.ru_utime + r.ru_stime

    c0, t0 = cpu(), time.perf_counter()
    seg = rigidseg.segment(V, faces=F, mode=mode)
    wall, seconds = time.perf_counter() - t0, cpu() - c0
    labels = hashlib.sha256(b"".join(np.ascontiguousarray(l).tobytes() for l in seg.labels)).hexdigest()[:16]
    print(json.dumps({"wall": wall, "cpu": seconds, "labels": labels, "package": rigidseg.__file__,
                      "stages": {k: round(v, 3) for k, v in seg.timings.items()}}))


def made_cases(names, data: pathlib.Path, scratch: pathlib.Path) -> dict:
    """The data argument of each case: the shared folder, or for pdance-15k a file made
    here with this build's re-triangulation, so that both builds segment the same mesh."""
    where = {name: data for name in names}
    if "pdance-15k" in names:
        from bench_quality import read_horse
        from bench_speed import denser

        V, F = denser(*read_horse(data / "pdance")[:2], 15500)
        where["pdance-15k"] = scratch / "pdance-15k.npz"
        np.savez(where["pdance-15k"], vertices=V, faces=F)
    return where


def run_child(name: str, mode: str, data: pathlib.Path, pythonpath) -> dict:
    env = dict(os.environ)
    env.pop("PYTHONPATH", None)
    if pythonpath:
        env["PYTHONPATH"] = str(pythonpath)
    r = subprocess.run([sys.executable, __file__, "--child", name, mode, str(data)], env=env,
                       capture_output=True, text=True, cwd=tempfile.gettempdir())
    if r.returncode != 0:
        raise RuntimeError(f"{name} {mode}: {r.stderr.strip().splitlines()[-1] if r.stderr.strip() else r.returncode}")
    return json.loads(r.stdout.strip().splitlines()[-1])


@contextlib.contextmanager
def busy_neighbours(count: int):
    """``count`` processes that each spin on one core until the block ends."""
    spinners = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(count)]
    try:
        yield
    finally:
        for p in spinners:
            p.kill()
            p.wait()


def build_revision(rev: str, target: pathlib.Path) -> None:
    """Install rigidseg at git revision ``rev`` of this repository into ``target``."""
    root = HERE.parent
    with tempfile.TemporaryDirectory() as scratch:
        tree = pathlib.Path(scratch) / "tree"
        subprocess.run(["git", "-C", str(root), "worktree", "add", "--detach", str(tree), rev], check=True)
        try:
            subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-build-isolation", "--no-deps",
                            f"-Cbuild-dir={scratch}/build", "-w", f"{scratch}/dist", str(tree)], check=True)
            wheel = next(pathlib.Path(scratch, "dist").glob("rigidseg-*.whl"))
            subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--target", str(target),
                            str(wheel)], check=True)
        finally:
            subprocess.run(["git", "-C", str(root), "worktree", "remove", "--force", str(tree)], check=False)


def table(rows) -> str:
    out = ["| case | mode | other wall s | this wall s | wall this/other | other CPU s | this CPU s | "
           "CPU this/other | labels |", "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        out.append(f"| {r['case']} | {r['mode']} | {r['other']['wall']:.2f} | {r['this']['wall']:.2f} | "
                   f"{r['this']['wall'] / r['other']['wall']:.2f} | "
                   f"{r['other']['cpu']:.2f} | {r['this']['cpu']:.2f} | {r['cpu_ratio']:.2f} | "
                   f"{'identical' if r['identical'] else 'differ'} |")
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--against", help="directory holding the other installed rigidseg")
    ap.add_argument("--build", nargs=2, metavar=("REV", "DIR"), help="install git revision REV into DIR and stop")
    ap.add_argument("--data", default=os.environ.get("RIGIDSEG_DATA", str(HERE.parent.parent / "shared" / "data")))
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--cases", nargs="*", help=f"case names to keep ({', '.join(NAMES)})")
    ap.add_argument("--json", default=str(HERE / "results" / "builds.json"))
    ap.add_argument("--busy", type=int, default=0, help="processes that keep a core busy meanwhile")
    ap.add_argument("--child", nargs=3, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        child(*args.child)
        return 0
    if args.build:
        build_revision(args.build[0], pathlib.Path(args.build[1]))
        return 0
    if not args.against or not (pathlib.Path(args.against) / "rigidseg").is_dir():
        ap.error("--against must name a directory holding an installed rigidseg (make one with --build REV DIR)")
    data = pathlib.Path(args.data)
    cases = [c for c in CASES if not args.cases or c[0] in args.cases]
    runs = {}
    with tempfile.TemporaryDirectory() as scratch:
        where = made_cases({name for name, _ in cases}, data, pathlib.Path(scratch))
        with busy_neighbours(args.busy):
            for _ in range(args.repeats):
                for case in cases:
                    for build, path in (("other", args.against), ("this", None)):
                        runs.setdefault((case, build), []).append(run_child(*case, where[case[0]], path))
    rows = []
    for case in cases:
        row = {"case": case[0], "mode": case[1]}
        for build in ("other", "this"):
            got = runs[(case, build)]
            row[build] = {"wall": statistics.median(g["wall"] for g in got),
                          "cpu": statistics.median(g["cpu"] for g in got),
                          "stages": got[-1]["stages"], "package": got[-1]["package"]}
        row["cpu_ratio"] = row["this"]["cpu"] / row["other"]["cpu"]
        row["identical"] = len({g["labels"] for b in ("other", "this") for g in runs[(case, b)]}) == 1
        rows.append(row)
    print(f"machine: {json.dumps(machine_info())}")
    print(table(rows))
    write_json(args.json, {"machine": machine_info(), "against": str(args.against), "repeats": args.repeats,
                           "busy_neighbours": args.busy, "rows": rows})
    return 0


if __name__ == "__main__":
    sys.exit(main())
