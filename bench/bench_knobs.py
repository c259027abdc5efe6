"""Does each of rigidseg's additions to the paper earn its place, on the originals and on
re-triangulated copies?

Every addition is turned off alone (the ``paper`` preset turns them all off at once) and
the datasets of ``bench_triangulation.py`` are segmented with and without it: each skinned
character with smooth and rigid weights, horse-gallop and pdance (ERMS), on the original
mesh and on its copies at about 0.5x, 1x and 2x the vertex count, irregular ones with
sliver islands included. Additions that act only in time-varying mode are run in that
mode only. The additions for unconstrained sequences alone (``recheck_frames``,
``sequence_merge_gain`` and the soft test off on the tracked points) are measured by
``bench_unconstrained.py``.

Per addition and dataset the table gives what turning it off changes against the
defaults: the original mesh's score and the copies' mean (FAE in points, ERMS in
percent; positive: worse without it) with the original's cluster count (ERMS falls as
clusters are added), the rows meeting the triangulation targets, the run time against
the defaults' and the time-varying rows' split and merge events per frame (from the
first full window on, as ``bench_quality.py`` counts them). Horse-gallop and pdance are
run in time-varying mode too, scored by their cluster counts and events only.

An addition earns its place where turning it off makes some row worse by more than
``--margin`` (FAE points; ERMS: the same number in percent) on the original or the
copies' mean, makes the run more than 10% slower, or gives a time-varying row more than
a quarter more events per frame (and at least ``FLICKER_SLACK`` more). One copy's result
often turns on a single split decided either way (the smooth cheburashka moves by
several points with any small change of the weights): ``--seeds`` makes more copies of
each kind. JSON with machine info in ``results/knobs.json``.

    python bench/bench_knobs.py
    python bench/bench_knobs.py --only wolf --knobs cut_contrast,boundary
"""
from __future__ import annotations

import argparse
import json
import os
import pathlib
import sys

import numpy as np

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from bench_common import machine_info, write_json  # noqa: E402
from bench_triangulation import COPIES, collect, datasets, group_scores, row_groups  # noqa: E402

BOTH = ("global", "time-varying")
#: events per frame a row may gain before it counts as flicker: a fifth of the at most one
#: split or merge per 2 frames that temporal coherence allows (bench_quality.py)
FLICKER_SLACK = 0.1
#: name -> (overrides that turn the addition off, modes it acts in)
ABLATIONS = {
    "skip_rigid": ({"skip_rigid": False}, BOTH),
    "cut_contrast": ({"cut_contrast": 0.0}, BOTH),
    "boundary": ({"boundary": "none"}, BOTH),
    "recheck_growth": ({"recheck_growth": 0.0}, BOTH),
    "retry": ({"retry_eigengap_threshold": 0.0}, BOTH),
    "min_cluster_size": ({"min_cluster_size": 0.05}, BOTH),
    "edge_unit": ({"edge_unit": "edge"}, BOTH),
    "sequence_refine": ({"sequence_refine": "none"}, BOTH),
    "sequence_split_gain": ({"sequence_split_gain": 0.0}, BOTH),
    "sequence_assign": ({"sequence_assign": "rigid"}, BOTH),
    "global-merge": ({"time_varying_method": "stream"}, ("time-varying",)),
    "switch_cost": ({"switch_cost": 0.0}, ("time-varying",)),
    "window_merge_soft_ratio": ({"window_merge_soft_ratio": 0.0}, ("time-varying",)),
    "window_merge_bridges": ({"window_merge_bridges": False}, ("time-varying",)),
    "window_merge_gate": ({"window_merge_gate": 0.0}, ("time-varying",)),
    "paper": ({"preset": "paper"}, BOTH),
}


def configs_for(knobs):
    """mode -> {"default": {}, knob: overrides, ...} for the knobs acting in that mode."""
    def pick(mode):
        out = {k: ABLATIONS[k][0] for k in knobs if mode in ABLATIONS[k][1]}
        return {"default": {}, **out} if out else {}
    return pick


def verdicts(rows, knobs, margin: float):
    """Per knob: each row group's change when it is off, the rows meeting the targets,
    the time ratio, the time-varying copies' split and merge events per frame, and
    whether it earns its place."""
    out = {}
    groups = row_groups(rows)
    for knob in ["default"] + list(knobs):
        per_group, met, seconds, base_seconds, events, base_events = {}, 0, 0.0, 0.0, [], []
        for key, group in groups:
            if knob not in group[0]["results"]:
                continue
            g, d = group_scores(group, knob), group_scores(group, "default")
            if g is None:
                continue
            scale = 100.0 / d["original"] if g["erms"] and d["original"] > 0 else 1.0
            scored = g["erms"] is not None  # a capture's time-varying rows: K and events only
            per_group["/".join(key)] = {
                "original": g["original"], "mean": g["mean"], "worst": g["worst"], "erms": g["erms"],
                "k_original": g["k_original"], "k_copies": g["k_copies"], "met": g["met"],
                "events_original": g["events_original"], "events_copies": g["events_copies"],
                "original_change": (g["original"] - d["original"]) * scale if scored else None,
                "mean_change": (g["mean"] - d["mean"]) * scale if scored else None}
            met += g["met"]
            seconds += g["seconds"]
            base_seconds += d["seconds"]
            if key[2] == "time-varying":
                events += [g["events_original"], g["events_copies"]]
                base_events += [d["events_original"], d["events_copies"]]
        changes = [c for v in per_group.values() for c in (v["original_change"], v["mean_change"]) if c is not None]
        worse, better = (float(max(changes)), float(min(changes))) if changes else (0.0, 0.0)
        ratio = seconds / base_seconds if base_seconds else float("nan")
        ev = float(np.mean(events)) if events else None
        base_ev = float(np.mean(base_events)) if base_events else None
        # more events on a time-varying row: a part changes where the motion does not
        flicker = any(e > 1.25 * b + FLICKER_SLACK for e, b in zip(events, base_events))
        out[knob] = {"groups": per_group, "rows_met": int(met), "rows": len(per_group), "time_ratio": ratio,
                     "worst_change": worse, "best_change": better, "events_per_frame": ev,
                     "default_events_per_frame": base_ev, "quality": worse > margin, "speed": ratio > 1.1,
                     "coherence": bool(flicker)}
        out[knob]["earns"] = knob == "default" or any(out[knob][k] for k in ("quality", "speed", "coherence"))
    return out


def knob_table(result, margin: float) -> str:
    """One line per knob: the largest change either way, targets met, time, events, verdict."""
    lines = ["| turned off | worst change | best change | rows meeting targets | time vs default | "
             "events per frame (tv rows' mean) | earns its place |", "|---|---|---|---|---|---|---|"]
    for knob, v in result.items():
        ev = "-" if v["events_per_frame"] is None else f"{v['events_per_frame']:.2f}"
        if knob == "default":
            lines.append(f"| (defaults) | - | - | {v['rows_met']} of {v['rows']} | 1.00 | {ev} | - |")
            continue
        why = [k for k in ("quality", "speed", "coherence") if v[k]]
        lines.append(f"| {knob} | {v['worst_change']:+.1f} | {v['best_change']:+.1f} | {v['rows_met']} of {v['rows']} | "
                     f"{v['time_ratio']:.2f} | {ev} | {', '.join(why) if why else 'no'} |")
    return "\n".join(lines)


def change_table(result) -> str:
    """Per knob and row group: original and copies' mean change when it is off, with the
    original's cluster count; a capture's time-varying rows: the events per frame of the
    original and the copies' mean, and the original's mean cluster count."""
    keys = list(result["default"]["groups"])
    short = [k.replace("/poses-", "").replace("time-varying", "tv").replace("global", "gl").replace("/-/", "/")
             for k in keys]
    lines = ["| turned off | " + " | ".join(short) + " |", "|---|" + "---|" * len(keys)]

    def cell(g, change):
        if g["erms"] is None:
            return f"ev {g['events_original']:.2f} / {g['events_copies']:.2f} (K {g['k_original']:.1f})"
        if change:
            return f"{g['original_change']:+.1f} / {g['mean_change']:+.1f} (K {g['k_original']:.0f})"
        digits = 2 if g["erms"] else 1
        return f"{g['original']:.{digits}f} / {g['mean']:.{digits}f} (K {g['k_original']:.0f})"

    for knob, v in result.items():
        cells = ["" if v["groups"].get(k) is None else cell(v["groups"][k], knob != "default") for k in keys]
        lines.append(f"| {'(defaults)' if knob == 'default' else knob} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default=os.environ.get("RIGIDSEG_DATA", str(HERE.parent.parent / "shared" / "data")))
    ap.add_argument("--knobs", default=",".join(ABLATIONS), help=f"comma-separated of {list(ABLATIONS)}")
    ap.add_argument("--only", action="append", help="datasets whose name contains this (repeatable)")
    ap.add_argument("--copies", default=",".join(COPIES), help=f"comma-separated copies of {list(COPIES)}")
    ap.add_argument("--seeds", type=int, default=1, help="re-triangulations of each kind of copy")
    ap.add_argument("--margin", type=float, default=1.0,
                    help="change (FAE points, ERMS percent) above which an addition earns its place")
    ap.add_argument("--workers", type=int, default=2, help="processes (one segmentation each)")
    ap.add_argument("--json", default=str(HERE / "results" / "knobs.json"))
    args = ap.parse_args(argv)
    data = pathlib.Path(args.data)
    if not data.is_dir():
        print(f"bench_knobs: data folder {data} not found (set RIGIDSEG_DATA)", file=sys.stderr)
        return 2
    knobs = [k for k in args.knobs.split(",") if k]
    unknown = [k for k in knobs if k not in ABLATIONS]
    if unknown:
        print(f"bench_knobs: --knobs: unknown {unknown}; known: {list(ABLATIONS)}", file=sys.stderr)
        return 2
    names = [c for c in args.copies.split(",") if c]
    rows = collect(datasets(data, args.only, names, args.seeds), list(BOTH), configs_for(knobs), args.workers,
                   captures_time_varying=True)
    result = verdicts(rows, knobs, args.margin)
    print()
    print(knob_table(result, args.margin))
    print()
    print("Original / copies' mean change with the addition off (FAE points; ERMS percent); "
          "captures time-varying: events per frame, original / copies:\n")
    print(change_table(result))
    out = {"machine": machine_info(), "ablations": {k: ABLATIONS[k][0] for k in knobs}, "margin": args.margin,
           "copies": {n: COPIES[n] for n in names}, "seeds": args.seeds, "verdicts": result, "rows": rows}
    print(f"\nmachine: {out['machine']}\nwritten {write_json(args.json, out)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
