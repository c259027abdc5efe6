"""Fuzz: seeded mutations of every input format, of result folders and of parameter
values, run through the command line.

Each case must end within its time limit, without a traceback; a failure must be one
line and leave no ``--out`` (nor a temporary beside it); a success must label every
vertex of the input file, one label each. Cases run in two long-lived worker processes
(``rigidseg.cli.main`` in-process, so one import serves hundreds of cases); a worker
that overruns a case is killed and replaced, and the case counts as a hang.
"""
from __future__ import annotations

import json
import os
import random
import select
import shutil
import struct
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

import rigidseg

from test_hardening import (boxes, frames_folder, gltf_document, write_gltf, write_mdd, write_obj, write_off,
                            write_pc2, write_ply, write_stl)

CASES_PER_KIND = {
    "obj": 80, "off": 40, "ply-ascii": 40, "ply-binary": 40, "stl": 20,
    "npz": 30, "npy": 20, "pc2": 20, "mdd": 20, "glb": 36, "gltf": 30,
    "summary": 40, "labels": 24, "motions": 20, "params": 60,
}
CASE_SECONDS = 60  # a hang is a case that runs longer (normal cases take well under 2 s)
WORKERS = 2

WEIRD_NUMBERS = ["nan", "inf", "-inf", "1e308", "1e309", "-1e308", "1e300", "-0", "0", "-1", "-2", "99999",
                 "2147483648", "-2147483649", "1.5", "0x10", "", "abc", "1,5", "\xff\xfe", "1e-320", "+3", "--1",
                 "18446744073709551616", "3.0e", "."]
WEIRD_JSON = [None, -1, 0, 1, 2, 10 ** 12, 2 ** 70, -(2 ** 40), 1.5, -0.5, 1e308, "x", "", "../../etc/passwd",
              [], [0], [None], {}, {"a": 1}, True, False, [1] * 40]
WEIRD_FLAGS = ["0", "-1", "1", "2", "3", "1e24", str(10 ** 24), "nan", "inf", "-inf", "1e308", "0.5", "abc", "",
               "100000", "2147483648", "999999999999", "-0", "1:2:0", "::-1", "5:", "0:1", "global", "stream",
               "unconstrained", "none", "edge"]


# ----------------------------------------------------------------------------- inputs
def _writer(kind):
    return {"obj": (write_obj, ".obj"), "off": (write_off, ".off"),
            "ply-ascii": (lambda p, v, f: write_ply(p, v, f), ".ply"),
            "ply-binary": (lambda p, v, f: write_ply(p, v, f, binary=True, coord="float"), ".ply"),
            "stl": (write_stl, ".stl")}[kind]


@pytest.fixture(scope="module")
def corpus(tmp_path_factory):
    """The unmutated inputs: a small dynamic mesh in every format, and results to damage."""
    root = tmp_path_factory.mktemp("fuzz-corpus")
    V, F = boxes(num_frames=6, resolution=2)
    for kind in ("obj", "off", "ply-ascii", "ply-binary", "stl"):
        writer, ext = _writer(kind)
        frames_folder(root / kind, V, F, writer=writer, ext=ext)
    (root / "arrays").mkdir()
    np.savez(root / "arrays" / "a.npz", vertices=V, faces=F)
    for name, write in (("b.npy", lambda p: np.save(p, V)), ("c.pc2", lambda p: write_pc2(p, V)),
                        ("d.mdd", lambda p: write_mdd(p, V))):
        write(root / "arrays" / name)
        write_obj(root / "arrays" / (Path(name).stem + ".obj"), V[0], F)
    write_gltf(root / "arrays" / "e.glb", V, F)
    write_gltf(root / "arrays" / "f.gltf", V, F)
    from rigidseg import cli

    for mode in ("global", "time-varying"):
        assert cli.main(["segment", str(root / "obj"), "--out", str(root / f"result-{mode}"), "--mode", mode,
                         "--quiet"]) == 0
    parts = (V[0][:, 0] > 1).astype(np.int32)
    np.savez(root / "truth.npz", global_labels=parts, tv_labels=np.tile(parts, (6, 1)))
    return root


CHOICES = {"mode": ["global", "time-varying"], "sequence": ["auto", "dynamic", "unconstrained"],
           "eigengap_mode": ["relative", "absolute"], "distance": ["log", "frobenius", "residual"],
           "motion": ["cumulative", "incremental"], "length_unit": ["auto", "bbox", "edge"],
           "sequence_refine": ["graphcut", "naive", "none"], "sequence_assign": ["auto", "skinning", "rigid"],
           "unconstrained_method": ["track", "transfer"], "unconstrained_boundaries": ["surface", "tracked"],
           "unconstrained_tracking": ["template", "chain"],
           "time_varying_method": ["global-merge", "stream"], "boundary": ["motion", "none"],
           "match_prediction": ["velocity", "none"],
           "frames": ["1:5", "::2", "2:", "0:0", "5:1", "-3:", "1", "::-1", "0:99999999999999999999", "a:b"]}


def flag_value(name, flag_type, rng: random.Random) -> str:
    """A value for the parameter ``name``: mostly of its type or among its choices (so the
    range checks and the pipeline see it), sometimes anything."""
    if rng.random() < 0.2:
        return rng.choice(WEIRD_FLAGS)
    if name in CHOICES:
        return rng.choice(CHOICES[name] + ["bogus"])
    if flag_type is int:
        return str(rng.choice([0, 1, 2, 3, 5, 7, 40, -1, -5, 100000, 2 ** 31, 10 ** 24, 2 ** 63]))
    return rng.choice(["0", "0.5", "1", "1.01", "2", "3", "1e-9", "-1", "1e9", "1e308", "nan", "inf", "0.49"])


# ----------------------------------------------------------------------------- mutations
def mutate_text(data: bytes, rng: random.Random, header_counts: bool) -> bytes:
    lines = data.split(b"\n")
    choice = rng.randrange(10 if header_counts else 9)
    i = rng.randrange(len(lines))
    if choice == 0:
        del lines[i]
    elif choice == 1:
        lines.insert(i, lines[rng.randrange(len(lines))])
    elif choice == 2:
        j = rng.randrange(len(lines))
        lines[i], lines[j] = lines[j], lines[i]
    elif choice == 3:  # a number replaced
        words = lines[i].split(b" ")
        k = rng.randrange(len(words))
        words[k] = rng.choice(WEIRD_NUMBERS).encode("latin-1")
        lines[i] = b" ".join(words)
    elif choice == 4:
        junk = [b"w 1 2 3", b"f 1 2", b"f 1 1 2", b"f 0 1 2", b"f -99 1 2", b"f 1 2 99999", b"vt 0 0", b"# c",
                b"", b"o name", b"\xff\xfe\x00", b"v 1 2", b"3 0 1", b"2 0 1", b"end_header", b"ply",
                b"v 1e999 0 0", b"element vertex 5", b"f 1/2/3 2//3 3/1"]
        lines.insert(i, rng.choice(junk))
    elif choice == 5:
        return data[: rng.randrange(len(data) + 1)]
    elif choice == 6:
        return flip_bytes(data, rng)
    elif choice == 7:
        return b""
    elif choice == 8:
        lines[i] = lines[i].replace(b"v ", rng.choice([b"w ", b"vv ", b"V ", b"v\t", b"v"]), 1)
    else:  # a header count changed
        return change_count(data, rng)
    return b"\n".join(lines)


def benign_text(data: bytes, rng: random.Random, kind: str) -> bytes:
    """A change that keeps the file valid and its vertices: the run must succeed and
    label every vertex."""
    lines = data.rstrip(b"\n").split(b"\n")
    choice = rng.randrange(4)
    if choice == 0:  # comments (in the header of a PLY)
        if kind == "ply-ascii":
            lines.insert(2, b"comment fuzz")
        else:
            lines.insert(rng.randrange(1 if kind == "off" else 0, len(lines) + 1), b"# fuzz \xff comment")
    elif choice == 1:
        return b"\r\n".join(lines) + b"\r\n"
    elif choice == 2:
        return b"\n".join(line.replace(b" ", rng.choice([b"  ", b"\t", b" \t "])) + b"  " for line in lines) + b"\n"
    elif kind == "obj":  # texture/normal indices, relative indices, statements without geometry
        nv = sum(1 for line in lines if line.startswith(b"v "))
        out = [b"mtllib none.mtl", b"o fuzz"]
        for line in lines:
            if line.startswith(b"f ") and rng.random() < 0.5:
                ids = [int(t) for t in line.split()[1:]]
                line = b"f " + b" ".join((f"{i}/1/1" if rng.random() < 0.5 else f"{i - nv - 1}").encode() for i in ids)
            out.append(line)
        out[2:2] = [b"vt 0 0", b"vn 0 0 1", b"s off", b"usemtl m"]
        lines = out
    return b"\n".join(lines) + b"\n"


def change_count(data: bytes, rng: random.Random) -> bytes:
    head = data[:400]
    import re

    numbers = [m for m in re.finditer(rb"(?<![\w.])\d+(?![\w.])", head)]
    if not numbers:
        return flip_bytes(data, rng)
    m = rng.choice(numbers)
    value = int(m.group())
    new = rng.choice([value + 1, value - 1, value * 1000, 10 ** 12, 0, value + rng.randrange(1, 50),
                      max(0, value - rng.randrange(1, 50)), 2 ** 63, 2 ** 64 + 5])
    return data[: m.start()] + str(new).encode() + data[m.end():]


def flip_bytes(data: bytes, rng: random.Random) -> bytes:
    out = bytearray(data)
    if not out:
        return bytes(rng.randrange(256) for _ in range(8))
    for _ in range(rng.randrange(1, 6)):
        out[rng.randrange(len(out))] = rng.randrange(256)
    return bytes(out)


def mutate_binary(data: bytes, rng: random.Random) -> bytes:
    choice = rng.randrange(5)
    if choice == 0:
        return data[: rng.randrange(len(data) + 1)]
    if choice == 1:
        return flip_bytes(data, rng)
    if choice == 2:
        return data + bytes(rng.randrange(256) for _ in range(rng.randrange(1, 40)))
    if choice == 3:
        i = rng.randrange(len(data))
        return data[:i] + bytes(rng.randrange(256) for _ in range(rng.randrange(1, 13))) + data[i:]
    return change_count(data, rng)


def mutate_json(value, rng: random.Random, depth=0):
    """A copy of a JSON value with one leaf replaced, one key removed or one value
    replaced by something of another type."""
    if isinstance(value, dict) and value and depth < 8:
        key = rng.choice(sorted(value))
        out = dict(value)
        roll = rng.random()
        if roll < 0.15:
            del out[key]
        elif roll < 0.35:
            out[key] = rng.choice(WEIRD_JSON)
        else:
            out[key] = mutate_json(value[key], rng, depth + 1)
        return out
    if isinstance(value, list) and value and depth < 8:
        out = list(value)
        i = rng.randrange(len(out))
        roll = rng.random()
        if roll < 0.15:
            del out[i]
        elif roll < 0.3:
            out.append(rng.choice(WEIRD_JSON))
        elif roll < 0.45:
            out[i] = rng.choice(WEIRD_JSON)
        else:
            out[i] = mutate_json(out[i], rng, depth + 1)
        return out
    return rng.choice(WEIRD_JSON)


WEIRD_ARRAYS = [
    lambda a: a.astype(np.float64) + 0.5, lambda a: a.astype(np.complex128), lambda a: a[:0],
    lambda a: a.reshape(-1)[:5], lambda a: np.full_like(a, -7), lambda a: np.full_like(a, 2 ** 30),
    lambda a: np.array(["x"] * 3), lambda a: a.astype(np.float64) * np.nan, lambda a: np.zeros((2, 2, 2)),
    lambda a: a.astype(np.uint8), lambda a: np.array(7), lambda a: np.concatenate([a, a]),
    lambda a: a.astype(bool), lambda a: a.astype(np.float64) * 1e300,
]


def mutate_npz(path: Path, rng: random.Random) -> None:
    if rng.random() < 0.35:
        path.write_bytes(mutate_binary(path.read_bytes(), rng))
        return
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files}
    key = rng.choice(sorted(arrays))
    if rng.random() < 0.15:
        del arrays[key]
    else:
        try:
            arrays[key] = rng.choice(WEIRD_ARRAYS)(arrays[key])
        except ValueError:
            arrays[key] = np.zeros(0)
    np.savez(path, **arrays)


# ----------------------------------------------------------------------------- cases
def vertex_count(path: Path):
    """The number of vertices the file holds, read independently (None: not known)."""
    ext = path.suffix.lower()
    data = path.read_bytes()
    if ext == ".obj":
        return sum(1 for line in data.split(b"\n") if line.split()[:1] == [b"v"])
    if ext == ".off":
        lines = [ln.split(b"#")[0].split() for ln in data.split(b"\n")]
        lines = [ln for ln in lines if ln]
        head = lines[0][1:] if lines[0][0].endswith(b"OFF") else lines[0]
        head = head or lines[1]
        return int(head[0])
    if ext == ".ply":
        for line in data.split(b"\n"):
            if line.startswith(b"element vertex "):
                return int(line.split()[2])
    if ext in (".npz", ".npy"):
        a = np.load(path)
        a = a["vertices"] if ext == ".npz" else a
        return a.shape[1]
    if ext == ".pc2":
        return struct.unpack("<i", data[16:20])[0]
    if ext == ".mdd":
        return struct.unpack(">i", data[4:8])[0]
    return None


def make_cases(corpus: Path, work: Path):
    cases = []
    import dataclasses

    from rigidseg.cli.segment import MAIN
    from rigidseg.params import Params, field_type

    own_flag = {field: flag for flag, field, _, _ in MAIN}  # the others: --set NAME=VALUE
    fields = [(f.name, field_type(f.name)[0]) for f in dataclasses.fields(Params)]
    for kind, count in CASES_PER_KIND.items():
        for n in range(count):
            rng = random.Random(f"{kind}-{n}")
            case = work / f"{kind}-{n:03d}"
            case.mkdir(parents=True)
            out = case / "out"
            check_out, inputs = out, []
            if kind in ("obj", "off", "ply-ascii", "ply-binary", "stl"):
                src = case / "in"
                shutil.copytree(corpus / kind, src)
                victim = rng.choice(sorted(src.iterdir()))
                data = victim.read_bytes()
                binary = kind in ("ply-binary", "stl")
                if not binary and rng.random() < 0.25:
                    for other in sorted(src.iterdir()):  # every frame alike, so the sequence stays dynamic
                        other.write_bytes(benign_text(other.read_bytes(), random.Random(f"{kind}-{n}"), kind))
                elif binary and rng.random() < 0.7:
                    victim.write_bytes(mutate_binary(data, rng))
                else:
                    victim.write_bytes(mutate_text(data, rng, kind in ("off", "ply-ascii", "ply-binary")))
                argv = ["segment", str(src), "--out", str(out), "--quiet"]
                inputs = sorted(src.iterdir())
            elif kind in ("npz", "npy", "pc2", "mdd", "glb", "gltf"):
                name = {"npz": "a.npz", "npy": "b.npy", "pc2": "c.pc2", "mdd": "d.mdd", "glb": "e.glb",
                        "gltf": "f.gltf"}[kind]
                shutil.copytree(corpus / "arrays", case / "in")
                victim = case / "in" / name
                if kind == "npz":
                    mutate_npz(victim, rng)
                elif kind in ("glb", "gltf") and rng.random() < 0.7:
                    V, F = boxes(num_frames=6, resolution=2)
                    doc, blob = gltf_document(V, F)
                    doc = mutate_json(doc, rng)
                    try:
                        write_gltf(victim, V, F, doc=doc, blob=blob)
                    except (TypeError, KeyError, IndexError, AttributeError):
                        victim.write_text(json.dumps(doc))
                else:
                    data = victim.read_bytes()
                    victim.write_bytes(mutate_text(data, rng, False) if kind == "gltf" else mutate_binary(data, rng))
                argv = ["segment", str(victim), "--out", str(out), "--quiet"]
                inputs = [victim]
            elif kind in ("summary", "labels", "motions"):
                mode = rng.choice(["global", "time-varying"])
                res = case / "result"
                shutil.copytree(corpus / f"result-{mode}", res)
                if kind == "summary":
                    summary = json.loads((res / "summary.json").read_text())
                    if rng.random() < 0.2:
                        (res / "summary.json").write_bytes(mutate_binary((res / "summary.json").read_bytes(), rng))
                    else:
                        (res / "summary.json").write_text(json.dumps(mutate_json(summary, rng)))
                else:
                    mutate_npz(res / f"{kind}.npz", rng)
                command = rng.choice(["view", "export", "evaluate", "render"])
                if command == "view":
                    check_out = case / "v.html"
                    argv = ["view", str(res), "--out", str(check_out), "--quiet"]
                elif command == "export":
                    check_out = case / "exp"
                    argv = ["export", str(res), "--motions", str(case / "m.csv"), "--labels", str(case / "l.json"),
                            "--ply", str(check_out), "--quiet"] + (["--gltf", str(case / "a.glb")] if mode == "global" else [])
                elif command == "evaluate":
                    check_out = case / "e.json"
                    argv = ["evaluate", str(res), "--truth", str(corpus / "truth.npz"), "--json", str(check_out)]
                else:
                    check_out = None
                    argv = ["render", str(res), "--frames", "0", "--size", "64x48", "--out", str(case / "pics"), "--quiet"]
                argv += ["--input", str(corpus / "obj")] if command != "evaluate" and rng.random() < 0.5 else []
            else:  # parameter values
                argv = ["segment", str(corpus / "obj"), "--out", str(out), "--quiet"]
                if rng.random() < 0.3:
                    params = mutate_json({"params": json.loads((corpus / "result-global" / "summary.json").read_text())["params"]}, rng)
                    (case / "p.json").write_text(json.dumps(params))
                    argv += ["--params", str(case / "p.json")]
                for _ in range(rng.randrange(1, 4)):
                    name, flag_type = rng.choice(fields)
                    value = flag_value(name, flag_type, rng)
                    argv += [own_flag[name], value] if name in own_flag else ["--set", f"{name}={value}"]
                if rng.random() < 0.3:
                    argv += ["--mode", "global"]
                inputs = sorted((corpus / "obj").iterdir())
            cases.append({"name": case.name, "argv": argv, "out": str(check_out) if check_out else None,
                          "inputs": [str(p) for p in inputs]})
    return cases


# ----------------------------------------------------------------------------- workers
WORKER = r"""
import contextlib, io, json, os, resource, sys, traceback
proto = os.fdopen(os.dup(1), "w")
import numpy, scipy.sparse.csgraph
import rigidseg.cli as cli
import rigidseg.pipeline, rigidseg.io, rigidseg.viz.view, rigidseg.export.writers, rigidseg.evaluation
limit = int(sys.argv[1])
resource.setrlimit(resource.RLIMIT_AS, (limit, limit))  # a runaway allocation fails, it does not swap
proto.write("ready\n"); proto.flush()
for line in sys.stdin:
    case = json.loads(line)
    err, out = io.StringIO(), io.StringIO()
    tb = None
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
            code = cli.main(case["argv"])
    except SystemExit as e:
        code = e.code if isinstance(e.code, int) else 2
    except BaseException:
        code, tb = None, traceback.format_exc()
    proto.write(json.dumps({"name": case["name"], "code": code, "stderr": err.getvalue(), "traceback": tb}) + "\n")
    proto.flush()
"""


class Worker:
    def __init__(self, limit):
        self.limit = limit
        self.proc = subprocess.Popen([sys.executable, "-c", WORKER, str(limit)], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, bufsize=1)
        assert self.proc.stdout.readline().strip() == "ready"
        self.case = None
        self.started = 0.0

    def send(self, case):
        self.case, self.started = case, time.monotonic()
        self.proc.stdin.write(json.dumps(case) + "\n")
        self.proc.stdin.flush()

    def kill(self):
        self.proc.kill()
        self.proc.wait()


def run_cases(cases, limit):
    results, pending = {}, list(cases)
    workers = [Worker(limit) for _ in range(WORKERS)]
    try:
        while pending or any(w.case for w in workers):
            for w in workers:
                if w.case is None and pending:
                    w.send(pending.pop(0))
            busy = [w for w in workers if w.case]
            ready, _, _ = select.select([w.proc.stdout for w in busy], [], [], 1.0)
            for w in busy:
                if w.proc.stdout in ready:
                    line = w.proc.stdout.readline()
                    if line:
                        r = json.loads(line)
                        r["seconds"] = time.monotonic() - w.started
                        results[w.case["name"]] = r
                        w.case = None
                        continue
                    results[w.case["name"]] = {"name": w.case["name"], "code": None, "stderr": "",
                                               "traceback": "worker died (a crash of the process)"}
                elif time.monotonic() - w.started < CASE_SECONDS:
                    continue
                else:
                    results[w.case["name"]] = {"name": w.case["name"], "code": None, "stderr": "", "hang": True,
                                               "traceback": None}
                w.kill()
                workers[workers.index(w)] = replacement = Worker(limit)
                replacement.case = None
    finally:
        for w in workers:
            w.kill()
    return results


def check(case, r):
    """Why the case's outcome breaks a property ('' when it does not)."""
    if r.get("hang"):
        return f"hang: no end within {CASE_SECONDS} s"
    if r["traceback"]:
        return "traceback:\n" + r["traceback"][-1500:]
    lines = r["stderr"].strip().splitlines()
    out = Path(case["out"]) if case["out"] else None
    if r["code"] != 0:
        if len(lines) != 1:
            return f"error of {len(lines)} lines: {r['stderr'][-600:]}"
        if out is not None and out.exists() and case["argv"][0] == "segment":
            return f"exit {r['code']} but --out {out} exists"
        if out is not None and out.exists() and case["argv"][0] in ("view", "evaluate"):
            return f"exit {r['code']} but {out} was written"
        if out is not None and [p for p in out.parent.iterdir() if p.name.startswith(f".{out.name}.")]:
            return "a temporary was left beside the output"
        return ""
    if case["argv"][0] == "segment":
        counts = [vertex_count(Path(p)) for p in case["inputs"]]
        got = [len(labels) for labels in rigidseg.Segmentation.load(case["out"]).labels]
        if len(counts) == len(got):  # one file per frame
            want = counts
        else:  # one file for all frames
            want = [counts[0]] * len(got)
        if any(w is not None and w != g for w, g in zip(want, got)):
            return f"exit 0 with {got} labels per frame for {want} vertices"
    return ""


def test_fuzz_inputs_results_and_parameters(corpus, tmp_path):
    cases = make_cases(corpus, tmp_path / "cases")
    assert len(cases) >= 300
    import resource

    # the address space a worker may use: far beyond what these tiny inputs need
    limit = 6 * 1024 ** 3
    if resource.getrlimit(resource.RLIMIT_AS)[1] not in (resource.RLIM_INFINITY,):
        limit = min(limit, resource.getrlimit(resource.RLIMIT_AS)[1])
    started = time.monotonic()
    results = run_cases(cases, limit)
    problems = {c["name"]: check(c, results[c["name"]]) for c in cases}
    outcome = Counter("hang" if results[n].get("hang") else "traceback" if results[n]["traceback"]
                      else "ok" if results[n]["code"] == 0 else "error" for n in results)
    print(f"\nfuzz: {len(cases)} cases in {time.monotonic() - started:.0f} s: {dict(outcome)}; per kind: "
          + ", ".join(f"{k} {sum(1 for c in cases if c['name'].startswith(k + '-') and results[c['name']]['code'] == 0)}"
                      f"/{v} ok" for k, v in CASES_PER_KIND.items()))
    bad = {n: p for n, p in problems.items() if p}
    assert not bad, "\n\n".join(f"{n}: {' '.join(next(c['argv'] for c in cases if c['name'] == n))}\n{p}"
                                for n, p in list(bad.items())[:8])
