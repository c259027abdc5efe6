"""``rigidseg segment``: segment a sequence and write the result folder.

A few parameters have flags of their own (:data:`MAIN`); every :class:`rigidseg.Params`
field is reachable through ``--set NAME=VALUE`` and ``--params FILE``, and listed by
``--help-all``. The flags of earlier releases (:data:`DEPRECATED`) still work for one
release, as ``--set``, with a warning.
"""
from __future__ import annotations

import argparse
import dataclasses
import sys

from ..params import Params

EXAMPLES = """examples:
  rigidseg segment capture/ --out result/
  rigidseg segment 'frames/*.ply' --out result/ --mode global --num-clusters 12
  rigidseg segment capture/ --out result/ --set min_cluster_size=0.02 --set distance=frobenius
  rigidseg segment capture/ --out paper/ --preset paper          # the method as the report describes it
  rigidseg segment capture/ --out again/ --params result/summary.json --overwrite   # the same labels
  rigidseg segment take.abc --out result/ --mode global          # Alembic, FBX: through Blender
  rigidseg segment shot.usdc --out result/ --fps 12              # USD: with the usd extra
  rigidseg segment cache.pc2 --mesh body.obj --out result/
  rigidseg match capture/ --out matches/ && rigidseg segment capture/ --matches matches/ --out result/

Every parameter, with its default, and the options not shown here (--matches,
--displacements, --export-meshes, --progress): rigidseg segment --help-all
"""

#: The parameters with a flag of their own: (flag, Params field, metavar, help).
MAIN = [
    ("--mode", "mode", "MODE", "time-varying (default: one segmentation per frame) | global (one for the sequence)"),
    ("--sequence", "sequence", "KIND", "auto (default) | dynamic (one connectivity) | unconstrained (each frame its own)"),
    ("--num-clusters", "num_clusters", "K", "global mode: end with exactly K clusters"),
    ("--window", "window", "N", "frames per time window (default 5)"),
    ("--frames", "frames", "START:STOP:STEP", "selection of the input frames"),
    ("--seed", "seed", "N", "k-means++ seed (default 0; the same input and seed give the same labels)"),
]

#: Flags of earlier releases, now ``--set FIELD=VALUE``: flag -> field (removed in the next release).
DEPRECATED = {f"--{name.replace('_', '-')}": name for name in (
    "min_cluster_size", "merge_threshold", "eigengap_threshold", "eigengap_mode", "max_clusters", "distance", "motion",
    "length_unit", "eps", "rigid_tolerance",
    "cut_contrast", "sequence_refine", "sequence_assign", "sequence_split_gain", "sequence_merge_gain",
    "recheck_frames", "window_merge_soft_ratio", "window_merge_gate", "retry_eigengap_threshold",
    "unconstrained_method", "unconstrained_boundaries", "time_varying_method", "fit_rings", "boundary")}
DEPRECATED["--prediction"] = "match_prediction"
# retired per-kind twins: their field now applies to every kind of input
DEPRECATED["--unconstrained-eigengap-threshold"] = "eigengap_threshold"
DEPRECATED["--unconstrained-fit-rings"] = "fit_rings"
#: Switches of earlier releases: flag -> (field, value as --set takes it).
DEPRECATED_SWITCHES = {"--no-skip-rigid": ("skip_rigid", "false"),
                       "--no-window-merge-bridges": ("window_merge_bridges", "false")}

#: Options of segment that --help leaves to --help-all: (flag, metavar, help).
OTHER = [
    ("--matches", "DIR", "unconstrained sequences: read DIR/matches.npz (from `rigidseg match`) instead of "
                         "registering the frames (recorded in summary.json by path and sha256)"),
    ("--displacements", "FILE.npz", "unconstrained sequences: per-vertex displacements disp_k of frame k towards "
                                    "k+1 (external motion, e.g. scene flow) instead of the registration (recorded "
                                    "as --matches is)"),
    ("--export-meshes", None, "also write meshes/<frame>.ply coloured by cluster"),
    ("--progress", None, "show the progress bar even when not a terminal"),
]


class _ParamAction(argparse.Action):
    """Appends ``(field, text, flag)`` to ``args.param_changes``, in command-line order (a
    later value of a field wins); ``field`` None: the text is ``NAME=VALUE`` (``--set``)."""

    def __init__(self, option_strings, dest, field=None, const_text=None, deprecated=False, **kwargs):
        self.field, self.const_text, self.deprecated = field, const_text, deprecated
        super().__init__(option_strings, dest, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None):
        text = self.const_text if self.const_text is not None else values
        if self.deprecated:
            shown = text if self.const_text is not None else "VALUE"
            print(f"{parser.prog}: warning: {option_string} is deprecated and goes in the next release; "
                  f"use --set {self.field}={shown}", file=sys.stderr)
        namespace.param_changes = list(getattr(namespace, "param_changes", None) or []) + [
            (self.field, text, option_string)]


class _HelpAll(argparse.Action):
    def __init__(self, option_strings, dest, **kwargs):
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None):
        parser.print_help()
        print("\n" + help_all())
        parser.exit()


def add_parameter_options(p, group=None) -> None:
    """The parameter options of ``segment`` (and ``batch``): MAIN, --preset, --params,
    --set, and the deprecated flags, hidden."""
    g = group or p
    p.set_defaults(param_changes=[])
    for flag, field, metavar, text in MAIN:
        g.add_argument(flag, action=_ParamAction, field=field, dest="param_changes", metavar=metavar, help=text)
    g.add_argument("--preset", metavar="NAME",
                   help="start from a named set of parameters: paper (the report's method, none of rigidseg's "
                        "additions) or default")
    g.add_argument("--params", metavar="FILE",
                   help="start from the parameters of an earlier run: its summary.json (segment: and its "
                        "--matches/--displacements file, checked by hash), or any JSON {\"params\": {...}}")
    g.add_argument("--set", action=_ParamAction, dest="param_changes", metavar="NAME=VALUE",
                   help="set any parameter (repeatable; on top of --preset/--params; see --help-all)")
    for flag, field in DEPRECATED.items():
        p.add_argument(flag, action=_ParamAction, field=field, deprecated=True, dest="param_changes",
                       help=argparse.SUPPRESS)
    for flag, (field, text) in DEPRECATED_SWITCHES.items():
        p.add_argument(flag, action=_ParamAction, field=field, const_text=text, deprecated=True, nargs=0,
                       dest="param_changes", help=argparse.SUPPRESS)


def add_parser(sub) -> None:
    p = sub.add_parser("segment", help="segment a mesh sequence into rigid parts",
                       description="Segment a folder (or glob) of mesh frames into rigidly moving parts.",
                       epilog=EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--help-all", action=_HelpAll, help="also list every parameter with its default, and the "
                                                       "options not shown here")
    p.add_argument("input", help="folder of OBJ/PLY/OFF/STL frames, a glob pattern, or one file: .npz, .npy, "
                                 ".pc2, .mdd, .gltf/.glb, .anime, .usd/.usda/.usdc/.usdz, .abc, .fbx")
    p.add_argument("--out", required=True, help="result folder (refused if it exists, unless --overwrite)")
    add_parameter_options(p)
    p.add_argument("--mesh", metavar="FILE", help="mesh file with the faces of .npy/.pc2/.mdd frames "
                                  "(default: a mesh file of the same stem beside them)")
    p.add_argument("--fps", dest="input_fps", type=float, metavar="FPS",
                   help="glTF/USD/Alembic/FBX input: sample the animation at this rate "
                        "(default: its keyframes, or every frame)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing result folder")
    p.add_argument("--quiet", action="store_true", help="print nothing on success")
    for flag, metavar, _ in OTHER:
        if metavar is None:
            p.add_argument(flag, action="store_true", default=None if flag == "--progress" else False,
                           help=argparse.SUPPRESS)
        else:
            p.add_argument(flag, metavar=metavar, help=argparse.SUPPRESS)
    p.set_defaults(run=run)


def help_all(width: int = 100) -> str:
    """The text ``--help-all`` adds to ``--help``: the other options, every parameter with
    its default and the first sentence of its description in :class:`Params`' docstring,
    and the deprecated flags."""
    import textwrap

    from ..params import AUTO, PRESETS

    lines = ["other options:"]
    for flag, metavar, text in OTHER:
        lines.append(f"  {flag}{' ' + metavar if metavar else ''}")
        lines += textwrap.wrap(text, width, initial_indent=" " * 8, subsequent_indent=" " * 8)
    lines += ["", f"parameters (--set NAME=VALUE; --params FILE; --preset {' | '.join(PRESETS)}), with their "
                  "defaults:"]
    docs = _field_docs()
    for f in dataclasses.fields(Params):
        kind, text = docs.get(f.name, ("", ""))
        default = _shown_default(f.default)
        if f.default is None and all(f.name in AUTO[k] for k in AUTO):
            default += " (by input kind: " + ", ".join(f"{k} {_shown_default(AUTO[k][f.name])}" for k in AUTO) + ")"
        lines.append(f"  {f.name} = {default}" + (f"   [{kind}]" if kind else ""))
        lines += textwrap.wrap(text, width, initial_indent=" " * 8, subsequent_indent=" " * 8)
    lines += ["", "deprecated flags (they go in the next release; each is a --set):"]
    old = [f"{flag} -> --set {field}=VALUE" for flag, field in DEPRECATED.items()]
    old += [f"{flag} -> --set {field}={text}" for flag, (field, text) in DEPRECATED_SWITCHES.items()]
    lines += ["  " + line for line in old]
    return "\n".join(lines)


def _shown_default(value) -> str:
    if value is None:
        return "none"
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, tuple):
        return ",".join(repr(v) for v in value)
    return str(value)


def _field_docs() -> dict:
    """field -> (type, first sentence of its description), from the numpydoc of Params."""
    import inspect
    import re

    doc = inspect.cleandoc(Params.__doc__ or "")
    body = doc.split("Attributes\n----------\n", 1)[-1]
    out, name, kind, text = {}, None, "", []
    for line in body.splitlines() + ["END : end"]:
        head = re.match(r"^(\w+) : (.*)$", line)
        if head or not line.startswith(" "):
            if name:
                words = " ".join(" ".join(text).split())
                first = re.split(r"(?<!e\.g)(?<!i\.e)\.\s+(?=[A-Z0-9`(\"])", words, maxsplit=1)[0]
                out[name] = (kind, first if first.endswith("...") else first.rstrip(".") + ".")
            name, kind, text = (head.group(1), head.group(2), []) if head else (None, "", [])
        else:
            text.append(line.strip())
    return out


def params_from_args(args) -> Params:
    """Params of --params or --preset (or the defaults), with the parameter flags and
    --set values in command-line order on top (each parsed with its field's type)."""
    from ..errors import InputError
    from ..params import parse_assignment, parse_value

    if getattr(args, "params", None) and getattr(args, "preset", None):
        raise InputError("give either --params or --preset, not both (--set changes values on top of either)")
    if getattr(args, "params", None):
        params = Params.from_summary(args.params)
    elif getattr(args, "preset", None):
        params = Params.preset(args.preset)
    else:
        params = Params()
    changes = {}
    for field, text, _flag in getattr(args, "param_changes", None) or []:
        name, value = parse_assignment(text) if field is None else (field, parse_value(field, text))
        changes[name] = value
    return params.replace(**changes)


def motion_input(args):
    """``(matches, displacements, record)``: the file given by --matches/--displacements, or
    the one recorded in --params' summary.json (an error if its content changed since),
    and its record for summary.json (``kind``, ``path``, ``sha256``; None without one)."""
    from pathlib import Path

    from ..errors import InputError
    from ..unconstrained.matching import MATCHES_FILE

    if args.matches and args.displacements:
        raise InputError("give either --matches or --displacements, not both")
    if args.matches or args.displacements:
        kind = "matches" if args.matches else "displacements"
        given = Path(args.matches or args.displacements)
        path = given / MATCHES_FILE if kind == "matches" and given.is_dir() else given
        # a missing file is named by the loader
        record = {"kind": kind, "path": str(path.resolve()), "sha256": _sha256(path)} if path.is_file() else None
        return args.matches, args.displacements, record
    record = _recorded(args.params) if args.params else None
    if record is None:
        return None, None, None
    kind, path = record["kind"], Path(record["path"])
    if not path.is_file():
        raise InputError(f"{path}: no such file (the {kind} recorded in {args.params}; give --{kind} FILE to use "
                         "another)")
    if _sha256(path) != record["sha256"]:
        raise InputError(f"{path}: its content (sha256) differs from the {kind} recorded in {args.params}: the "
                         f"labels would differ; give --{kind} {path} to use it as it is now")
    return (str(path), None, record) if kind == "matches" else (None, str(path), record)


def _recorded(summary_path):
    """The ``motion_input`` record of a summary.json (None when it has none)."""
    import json
    from pathlib import Path

    from ..errors import InputError

    path = Path(summary_path)
    path = path / "summary.json" if path.is_dir() else path
    record = json.loads(path.read_text()).get("motion_input")  # readable: Params.from_summary read it
    if record is None:
        return None
    ok = isinstance(record, dict) and record.get("kind") in ("matches", "displacements")
    ok = ok and all(isinstance(record.get(k), str) for k in ("path", "sha256"))
    if not ok:
        raise InputError(f"{path}: 'motion_input' must hold kind (matches or displacements), path and sha256")
    return record


def _sha256(path) -> str:
    import hashlib

    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def run(args) -> int:
    from pathlib import Path

    from ..atomic import check_output, disk_errors
    from ..errors import InputError
    from ..unconstrained.matching import MatchOptions
    from ..pipeline import segment
    from ..progress import ProgressBar
    from ..io import open_input

    params = params_from_args(args)
    matches, displacements, record = motion_input(args)
    out = check_output(args.out, overwrite=args.overwrite)  # before the computation, not after it
    sequence = open_input(args.input, faces=args.mesh, fps=args.input_fps)
    source = Path(sequence.source)
    if source.is_absolute() and (out.resolve() == source or out.resolve() in source.parents):
        raise InputError(f"{out}: is the input or holds it; the result would replace the input frames")
    with disk_errors(), ProgressBar(enabled=args.progress) as bar:
        seg = segment(sequence, params=params, progress=bar, matches=matches, displacements=displacements,
                      match_options=MatchOptions.from_params(params))
        # view, render and export open the input the same way
        seg.input_options = {k: v for k, v in (("mesh", str(Path(args.mesh).resolve()) if args.mesh else None),
                                               ("fps", args.input_fps)) if v is not None}
        if record is not None:  # inside the atomic save: a result never lacks the record of its motion
            summary = seg.summary
            seg.summary = lambda: {**summary(), "motion_input": record}
        seg.save(out, overwrite=args.overwrite, export_meshes=args.export_meshes,
                 sequence=sequence.select(params.frames))
    if not args.quiet:
        counts = seg.num_clusters
        total = sum(seg.timings.values())
        print(f"{len(seg)} frames, {min(counts)}-{max(counts)} clusters ({seg.mode}), "
              f"{len(seg.events)} events, {total:.1f} s -> {out}")
    return 0
