"""Unconstrained sequences: segmentation quality of re-meshed animations against
the same animation as a dynamic mesh, and whole-pipeline speed.

Datasets (every frame re-triangulated on its own by ``rigidseg.datasets.remesh.retriangulate`` at
0.8-1.25x the original vertex count, truth carried through):

* horse-gallop (no ground truth): the unconstrained labels are compared with the dynamic
  result mapped through the re-meshing truth (each new vertex takes the dynamic label of
  its source point), "FAE vs dynamic";
* skinned animations (``rigidseg.datasets.skinning``, default cylinder/poses-1 and wolf/poses-1)
  with their optimal segmentation (``rigidseg.evaluation.truth``): FAE of the dynamic run and of the
  unconstrained run, both against the truth carried through the re-meshing.

The unconstrained FAE is given over every vertex and, as ``bench_triangulation.py``
scores its copies, over the vertices whose source triangle carries one label of the
reference (the truth, or horse-gallop's dynamic result), with the share left out: a
vertex on a triangle that spans two parts moves as a blend of them, and no label is
right for it.

Both modes, default parameters, each unconstrained method of ``--methods`` (``track``, the
default, with its surface-refined boundaries and the velocity-predicted registration;
``track-independent``, the same with the pairs registered independently, the paper's
registration; ``track-tracked``, the default on the tracked trajectories' boundaries
only; ``track-rings2``, the default with 2-ring per-vertex fits,
``fit_rings = 2``; ``transfer``, the paper's loop), the registrations
computed once per dataset and set of options. Three more rows split the gap to the dynamic
mesh into its causes, with motion from the re-meshing's truth instead of a registration
(``run_ceiling``): ``exact-disp`` (the default method given the true displacements: what
is left is chaining them along the sequence), ``true-traj`` (frame 0's vertices with
their true trajectories: perfect tracking; what is left is the re-meshed geometry) and
``remeshed-dynamic`` (the same trajectories with the dynamic meshes' parameters: what one
re-triangulation alone costs the dynamic pipeline).
Speed: whole time-varying pipeline (registration in the executor + segmentation) on a
15k-vertex unconstrained sequence (horse frames re-triangulated at 15k
vertices), frames per second, median of ``--repeats``, per method; ``--speed-frames``
takes a comma-separated list of sequence lengths (the default 12,36: the whole-sequence
stage is a fixed cost, so short sequences run slower per frame).

    python bench/bench_unconstrained.py --data ../shared/data
    python bench/bench_unconstrained.py --horse-frames 0:12 --speed-frames 8 --repeats 1
"""
from __future__ import annotations

import argparse
import json
import os
import pathlib
import sys
import time

import numpy as np

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))


def remeshed(frames, faces, seed=0, size=None):
    from rigidseg.datasets import remesh

    out = []
    for k, v in enumerate(frames):
        rng = np.random.default_rng([seed, k])
        n = int(rng.uniform(0.8, 1.25) * (size or len(v)))
        out.append(remesh.retriangulate(v, faces, n, seed=int(rng.integers(2 ** 31)), oversample=3))
    return out


def fae_frames(labels, truth, masks=None):
    """FAE per frame; with ``masks``, the share of wrong vertices among the masked ones
    (clusters matched over every vertex, as ``bench_triangulation.py`` scores its copies)."""
    from rigidseg.evaluation import correct_vertices, frame_assignment_error

    if masks is None:
        return [frame_assignment_error(np.asarray(l, dtype=np.int64), np.asarray(t, dtype=np.int64))
                for l, t in zip(labels, truth)]
    return [1.0 - correct_vertices(np.asarray(l, dtype=np.int64), np.asarray(t, dtype=np.int64))[m].mean()
            for l, t, m in zip(labels, truth, masks)]


def single_label(frs, labels, faces):
    """Per re-meshed frame, its vertices whose source triangle carries one label of that
    frame's ``labels`` (on the original mesh): the others move as a blend of two parts,
    and no label is right for them."""
    out = []
    for fr, lab in zip(frs, labels):
        corners = np.asarray(lab)[faces[fr.face]]
        out.append((corners[:, 0] == corners[:, 1]) & (corners[:, 1] == corners[:, 2]))
    return out


def summary(fae, fae_single=None, masks=None):
    out = {"fae_worst": float(np.max(fae)), "fae_mean": float(np.mean(fae))}
    if fae_single is not None:
        out.update(fae_worst_single=float(np.max(fae_single)), fae_mean_single=float(np.mean(fae_single)),
                   left_out=float(np.mean([1.0 - m.mean() for m in masks])))
    return out


MATCH_OPTIONS = {}  # --match-options: MatchOptions overrides for the unconstrained runs
PARAMS = {}  # --params: Params overrides for the unconstrained runs
METHODS = ["track", "track-independent", "track-tracked", "track-chain", "track-rings2", "transfer", "exact-disp",
           "true-traj", "remeshed-dynamic"]  # --methods
#: methods that take their motion from the re-meshing's truth instead of a registration:
#: they split the gap to the dynamic mesh into its causes (see run_ceiling)
CEILINGS = ("exact-disp", "true-traj", "remeshed-dynamic")
#: what each method name runs: ``track`` (default: surface-refined boundaries, pairs
#: registered with the velocity prediction), the same with independent pairs (the
#: paper's registration, ``prediction="none"``), the same on the tracked trajectories'
#: boundaries only, and the paper's loop
METHOD_PARAMS = {
    "track": {"unconstrained_method": "track", "unconstrained_boundaries": "surface"},
    "track-independent": {"unconstrained_method": "track", "unconstrained_boundaries": "surface"},
    "track-tracked": {"unconstrained_method": "track", "unconstrained_boundaries": "tracked"},
    "track-chain": {"unconstrained_method": "track", "unconstrained_boundaries": "surface",
                    "unconstrained_tracking": "chain"},
    "track-rings2": {"unconstrained_method": "track", "unconstrained_boundaries": "surface",
                     "fit_rings": 2},
    "transfer": {"unconstrained_method": "transfer"},
    "exact-disp": {"unconstrained_method": "track", "unconstrained_boundaries": "surface"},
    "true-traj": {},
    "remeshed-dynamic": {},
}
#: MatchOptions of a method on top of --match-options
METHOD_MATCH = {"track-independent": {"prediction": "none"}}


class Registrations:
    """The registrations of a dataset, computed once per set of MatchOptions and shared by
    the unconstrained runs that use them."""

    def __init__(self, unc, log, name):
        self.unc, self.log, self.name, self.cache = unc, log, name, {}

    def __call__(self, method):
        from rigidseg.unconstrained.matching import MatchOptions, match_sequence

        options = {**MATCH_OPTIONS, **METHOD_MATCH.get(method, {})}
        key = json.dumps(options, sort_keys=True)
        if key not in self.cache:
            t0 = time.perf_counter()
            self.cache[key] = match_sequence(self.unc, MatchOptions(**options))
            self.log(f"{self.name}: {len(self.cache[key])} pairs registered ({options or 'defaults'}) "
                     f"in {time.perf_counter() - t0:.1f} s")
        return self.cache[key]


def run(seq, method=None, **kw):
    import rigidseg
    from rigidseg.unconstrained.matching import MatchOptions

    if "faces" not in kw:  # unconstrained runs only
        options = {**MATCH_OPTIONS, **METHOD_MATCH.get(method, {})}
        if options and "matches" not in kw and "displacements" not in kw:
            kw["match_options"] = MatchOptions(**options)
        kw = {**kw, **METHOD_PARAMS.get(method, {}), **PARAMS}
    t0 = time.perf_counter()
    seg = rigidseg.segment(seq, **kw)
    return seg, time.perf_counter() - t0


def run_ceiling(method, frs, V, F, mode):
    """The unconstrained pipeline with motion from the re-meshing's truth, to split the gap
    between a re-meshed sequence and its dynamic mesh into its causes:

    * ``exact-disp``: the default ``track`` method given each re-meshed vertex's true
      displacement to frame k+1 (``--displacements``, no registration): what is left is the
      chaining of displacements along the sequence and the transfer;
    * ``true-traj``: frame 0's re-meshed vertices with their true positions in every frame
      segmented as a dynamic mesh with the parameters the ``track`` method gives its
      tracked points (``Params.resolve("tracked")``), each frame's vertex then
      labelled from the nearest of those points: perfect tracking; what is left is the
      re-meshed geometry itself and those parameters;
    * ``remeshed-dynamic``: the same trajectories segmented with the dynamic meshes' own
      parameters: the dynamic pipeline on one re-triangulation of the animation, with exact
      motion. Its distance to the dynamic row is what a triangulation alone costs the
      segmentation at those parameters (a floor for an unconstrained method run with them;
      other parameters move it, see ``true-traj``).

    Returns (labels per frame, mean cluster count, seconds)."""
    from scipy.spatial import cKDTree

    import rigidseg
    from rigidseg.datasets import remesh

    t0 = time.perf_counter()
    if method == "exact-disp":
        disp = [remesh.true_positions(frs[k], V[k + 1], F) - frs[k].vertices for k in range(len(frs) - 1)]
        seg, _ = run([(fr.vertices, fr.faces) for fr in frs], method, mode=mode, sequence="unconstrained",
                     displacements=disp)
        labels = seg.labels
    else:
        from rigidseg.params import Params

        tracks = np.stack([remesh.true_positions(frs[0], V[k], F) for k in range(len(frs))])
        inner = Params(mode=mode, **PARAMS)
        if method == "true-traj":
            inner = inner.resolve("tracked")  # as the track method runs it
        seg = rigidseg.segment(tracks, faces=frs[0].faces, params=inner)
        labels = [np.asarray(seg.labels[k])[cKDTree(tracks[k]).query(fr.vertices)[1]] for k, fr in enumerate(frs)]
    seconds = time.perf_counter() - t0
    return labels, float(np.mean([len(np.unique(l)) for l in labels])), seconds


def _run_method(method, unc, frs, V, F, mode, registrations):
    """(labels per frame, mean cluster count, seconds) of one unconstrained method."""
    if method in CEILINGS:
        return run_ceiling(method, frs, V, F, mode)
    seg, seconds = run(unc, method, mode=mode, matches=registrations(method))
    return seg.labels, float(np.mean(seg.num_clusters)), seconds


def bench_horse(data, frames_sel, log, seed=1):
    from rigidseg.datasets import remesh
    from rigidseg.io import load_sequence

    seq = load_sequence(str(data / "horse-gallop"), frames=frames_sel)
    V = np.stack([seq.read(i)[0] for i in range(len(seq))])
    F = seq.read(0)[1]
    t0 = time.perf_counter()
    frs = remeshed(V, F, seed=seed)
    log(f"horse-gallop: {len(frs)} frames re-meshed (seed {seed}) in {time.perf_counter() - t0:.1f} s")
    unc = [(fr.vertices, fr.faces) for fr in frs]
    registrations = Registrations(unc, log, "horse-gallop")
    rows = []
    for mode in ("global", "time-varying"):
        dyn, t_dyn = run(V, faces=F, mode=mode)
        ref = [remesh.carry_labels(fr, dyn.labels[k], F) for k, fr in enumerate(frs)]
        masks = single_label(frs, dyn.labels, F)
        for method in METHODS:
            labels, clusters, t_unc = _run_method(method, unc, frs, V, F, mode, registrations)
            fae = fae_frames(labels, ref)
            fae_single = fae_frames(labels, ref, masks)
            rows.append({"dataset": "horse-gallop", "mode": mode, "method": method, "seed": seed, "frames": len(frs),
                         "vertices": int(np.mean([len(v) for v, _ in unc])),
                         "dynamic": {"clusters": float(np.mean(dyn.num_clusters)), "seconds": t_dyn,
                                     "fae_worst": None, "fae_mean": None},
                         "unconstrained": {"clusters": clusters, "seconds": t_unc,
                                           **summary(fae, fae_single, masks)},
                         "note": "unconstrained FAE against the dynamic result (no ground truth); "
                                 "seconds exclude the registration"})
            log(format_rows(rows[-1:], header=False))
    return rows


def bench_skinned(data, name, log, seed=2):
    from rigidseg.datasets import remesh
    from rigidseg.datasets.skinning import make_animation
    from rigidseg.evaluation.truth import ground_truth

    character, poses = name.split("/")
    anim = make_animation(data / "skinned" / character, poses)
    gt = ground_truth(anim.vertices, anim.transforms, anim.faces, anim.smooth_weights, anim.bones, oracle=False)
    frs = remeshed(anim.vertices, anim.faces, seed=seed)
    unc = [(fr.vertices, fr.faces) for fr in frs]
    registrations = Registrations(unc, log, name)
    rows = []
    for mode in ("global", "time-varying"):
        truth = [gt.global_labels] * len(frs) if mode == "global" else list(gt.tv_labels)
        dyn, t_dyn = run(anim.vertices, faces=anim.faces, mode=mode)
        carried = [remesh.carry_labels(fr, truth[k], anim.faces) for k, fr in enumerate(frs)]
        masks = single_label(frs, truth, anim.faces)
        for method in METHODS:
            labels, clusters, t_unc = _run_method(method, unc, frs, anim.vertices, anim.faces, mode, registrations)
            rows.append({"dataset": name, "mode": mode, "method": method, "seed": seed, "frames": len(frs),
                         "vertices": int(np.mean([len(v) for v, _ in unc])),
                         "dynamic": {"clusters": float(np.mean(dyn.num_clusters)), "seconds": t_dyn,
                                     **summary(fae_frames(dyn.labels, truth))},
                         "unconstrained": {"clusters": clusters, "seconds": t_unc,
                                           **summary(fae_frames(labels, carried),
                                                     fae_frames(labels, carried, masks), masks)},
                         "note": "both against the optimal segmentation (carried through the re-meshing); "
                                 "seconds exclude the registration"})
            log(format_rows(rows[-1:], header=False))
    return rows


def bench_speed(data, n_frames, size, repeats, log):
    from rigidseg.io import load_sequence

    seq = load_sequence(str(data / "horse-gallop"), frames=f"0:{n_frames}")
    V = [seq.read(i)[0] for i in range(len(seq))]
    F = seq.read(0)[1]
    t0 = time.perf_counter()
    frs = remeshed(V, F, seed=3, size=int(size / 1.025))  # factors 0.8-1.25: mean ~size
    log(f"speed: {len(frs)} frames of ~{size} vertices re-meshed in {time.perf_counter() - t0:.1f} s")
    unc = [(fr.vertices, fr.faces) for fr in frs]
    out = {}
    for method in [m for m in METHODS if m not in CEILINGS]:  # the ceilings need the truth
        secs, stages = [], []
        for _ in range(repeats):
            seg, t = run(unc, method, mode="time-varying")
            secs.append(t)
            stages.append(seg.timings)
        med = float(np.median(secs))
        out[method] = {"frames": len(frs), "vertices": int(np.mean([len(v) for v, _ in unc])), "seconds": secs,
                       "median_seconds": med, "frames_per_second": len(frs) / med,
                       "stages_last_run": {k: round(v, 3) for k, v in stages[-1].items()}}
    return out


def _pct(x):
    return "-" if x is None else f"{100 * x:.1f}"


def format_rows(rows, header=True) -> str:
    head = (f"{'dataset':<22} {'mode':<12} {'method':<13} {'frames':>6} {'verts':>6} | {'dyn FAE w/m':>12} {'clus':>5} {'s':>6} | "
            f"{'unc FAE w/m':>12} {'clus':>5} {'s':>6}")
    lines = [head, "-" * len(head)] if header else []
    for r in rows:
        d, u = r["dynamic"], r["unconstrained"]
        lines.append(f"{r['dataset']:<22} {r['mode']:<12} {r.get('method', '-'):<13} {r['frames']:>6} {r['vertices']:>6} | "
                     f"{_pct(d['fae_worst']) + '/' + _pct(d['fae_mean']):>12} {d['clusters']:>5.1f} {d['seconds']:>6.1f} | "
                     f"{_pct(u['fae_worst']) + '/' + _pct(u['fae_mean']):>12} {u['clusters']:>5.1f} {u['seconds']:>6.1f}")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default=os.environ.get("RIGIDSEG_DATA", str(HERE.parent.parent / "shared" / "data")))
    ap.add_argument("--horse-frames", default="0:24", help="START:STOP:STEP of horse-gallop for the quality rows, or 'off'")
    ap.add_argument("--skinned", default="cylinder/poses-1,wolf/poses-1",
                    help="comma-separated CHARACTER/POSES, or 'off'")
    ap.add_argument("--methods", default=",".join(METHODS),
                    help=f"unconstrained methods to run, comma-separated, of {sorted(METHOD_PARAMS)}")
    ap.add_argument("--speed-frames", default="12,36",
                    help="comma-separated frame counts of the 15k-vertex speed runs (0: skip)")
    ap.add_argument("--speed-vertices", type=int, default=15000)
    ap.add_argument("--seeds", default="",
                    help="comma-separated re-meshing seeds of the quality rows, each dataset re-meshed once "
                         "per seed, with a mean over seeds (default: horse 1, skinned 2). FAE moves by "
                         "several points between re-meshings, so compare methods over several seeds")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", default=str(HERE / "results" / "unconstrained.json"))
    ap.add_argument("--params", default="{}", help="JSON Params overrides for the unconstrained runs")
    ap.add_argument("--match-options", default="{}",
                    help='JSON MatchOptions overrides, e.g. \'{"point_to_point_weight": 0.5}\'')
    args = ap.parse_args(argv)

    from bench_common import machine_info, write_json

    MATCH_OPTIONS.update(json.loads(args.match_options))
    PARAMS.update(json.loads(args.params))
    METHODS[:] = [m for m in args.methods.split(",") if m]
    unknown = [m for m in METHODS if m not in METHOD_PARAMS]
    if unknown:
        print(f"bench_unconstrained: unknown method {unknown[0]!r} (choose from {sorted(METHOD_PARAMS)})",
              file=sys.stderr)
        return 2
    if "unconstrained_method" in PARAMS or "unconstrained_boundaries" in PARAMS:
        print("bench_unconstrained: choose the methods with --methods, not --params", file=sys.stderr)
        return 2
    data = pathlib.Path(args.data)
    if not data.is_dir():
        print(f"bench_unconstrained: data folder {data} not found (set RIGIDSEG_DATA)", file=sys.stderr)
        return 2
    log = lambda text: print(text, flush=True)  # noqa: E731
    print(format_rows([]), flush=True)
    seeds = [int(x) for x in args.seeds.split(",") if x]
    rows = []
    for seed in seeds or [None]:
        if args.horse_frames != "off":
            rows += bench_horse(data, args.horse_frames, log, *([seed] if seed is not None else []))
        if args.skinned != "off":
            for name in args.skinned.split(","):
                rows += bench_skinned(data, name, log, *([seed] if seed is not None else []))
    lengths = [int(x) for x in args.speed_frames.split(",") if int(x) > 0]
    speed = {str(n): bench_speed(data, n, args.speed_vertices, args.repeats, log) for n in lengths} or None
    print()
    print(format_rows(rows))
    if len(seeds) > 1:
        print(f"\nmean over seeds {seeds} (unconstrained FAE worst/mean, %; then on the vertices whose "
              "source triangle carries one label, and the share left out):")
        groups = {}
        for r in rows:
            groups.setdefault((r["dataset"], r["mode"], r["method"]), []).append(r["unconstrained"])
        for (dataset, mode, method), us in groups.items():
            worst = np.mean([u["fae_worst"] for u in us])
            mean = np.mean([u["fae_mean"] for u in us])
            spread = np.ptp([u["fae_mean"] for u in us])
            single = (f"; single-label {100 * np.mean([u['fae_worst_single'] for u in us]):5.1f}/"
                      f"{100 * np.mean([u['fae_mean_single'] for u in us]):5.1f}, left out "
                      f"{100 * np.mean([u['left_out'] for u in us]):.1f}%")
            print(f"  {dataset:<22} {mode:<12} {method:<17} {100 * worst:5.1f}/{100 * mean:5.1f} "
                  f"(mean's range over seeds {100 * spread:.1f}){single}")
    for n, runs in (speed or {}).items():
        peer = runs.get("track-independent")
        for method, sp in runs.items():
            ratio = f", {sp['frames_per_second'] / peer['frames_per_second']:.2f}x track-independent" if peer else ""
            print(f"\nspeed ({method}, {n} frames): {sp['frames']} frames x {sp['vertices']} vertices, time-varying, "
                  f"whole pipeline: {sp['frames_per_second']:.2f} frames/s (median of {args.repeats}: "
                  f"{sp['median_seconds']:.1f} s{ratio}); stages of the last run {sp['stages_last_run']}")
    out = {"machine": machine_info(), "match_options": MATCH_OPTIONS, "params": PARAMS, "horse_frames": args.horse_frames, "rows": rows, "speed": speed}
    print(f"\nmachine: {out['machine']}\nwritten {write_json(args.json, out)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
