"""Resource limits: an input that declares far more data than it holds fails with a
one-line message under ``ulimit -v`` set to rigidseg's own baseline (the address space of
a complete run on a tiny input: interpreter, libraries, thread pools) plus 4x the input's
size, instead of allocating what it declares."""
from __future__ import annotations

import json
import shutil
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from test_hardening import boxes, frames_folder, gltf_document, write_gltf, write_mdd, write_obj, write_pc2, write_ply

pytestmark = pytest.mark.skipif(not shutil.which("bash") or not Path("/proc/self/status").exists(),
                                reason="needs bash (ulimit) and /proc")

# Runs the command line in this interpreter and reports the peak address space (kB).
PEAK = r"""
import sys
from rigidseg import cli
code = cli.main(sys.argv[1:])
peak = next(int(l.split()[1]) for l in open("/proc/self/status") if l.startswith("VmPeak:"))
print(f"VmPeak {peak}", file=sys.stderr)
sys.exit(code)
"""


def run_limited(args, limit_kb=None):
    command = " ".join(f"'{a}'" for a in [sys.executable, "-c", PEAK, *map(str, args)])
    limit = f"ulimit -v {limit_kb}; " if limit_kb else ""
    return subprocess.run(["bash", "-c", limit + "exec " + command], capture_output=True, text=True, timeout=600)


@pytest.fixture(scope="module")
def baseline_kb(tmp_path_factory):
    """Peak address space of a complete global run on a tiny sequence."""
    root = tmp_path_factory.mktemp("baseline")
    V, F = boxes(6)
    frames = frames_folder(root / "seq", V, F)
    r = run_limited(["segment", frames, "--out", root / "out", "--mode", "global", "--quiet"])
    assert r.returncode == 0, r.stderr
    return int(r.stderr.split("VmPeak")[1].split()[0])


def liars(folder: Path):
    """(name, input path) of files that each declare about 10^9 records or more."""
    V, F = boxes(6)
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    off = frames_folder(folder / "off", V[:1], F, writer=lambda p, v, f: p.write_text(
        f"OFF\n{10 ** 9} {len(f)} 0\n" + "".join(f"{x} {y} {z}\n" for x, y, z in v)
        + "".join(f"3 {a} {b} {c}\n" for a, b, c in f)), ext=".off")
    out.append(("off-vertices", off))
    for binary in (False, True):
        d = folder / f"ply-{binary}"
        frames_folder(d, V[:2], F, writer=lambda p, v, f: write_ply(p, v, f, binary=binary), ext=".ply")
        data = (d / "f1.ply").read_bytes().replace(f"element face {len(F)}".encode(), f"element face {10 ** 10}".encode())
        (d / "f1.ply").write_bytes(data)
        out.append((f"ply-faces-{'binary' if binary else 'ascii'}", d))
    for kind, writer, field in (("pc2", write_pc2, (16, "<i")), ("mdd", write_mdd, (4, ">i"))):
        p = folder / f"c.{kind}"
        writer(p, V)
        data = bytearray(p.read_bytes())
        data[field[0]:field[0] + 4] = struct.pack(field[1], 2 ** 31 - 1)
        p.write_bytes(bytes(data))
        write_obj(folder / "c.obj", V[0], F)
        out.append((kind, p))
    doc, blob = gltf_document(V, F)
    target = doc["accessors"][doc["meshes"][0]["primitives"][0]["targets"][0]["POSITION"]]
    target.pop("bufferView")
    target["count"] = 10 ** 10
    write_gltf(folder / "g.glb", V, F, doc=doc, blob=blob)
    out.append(("gltf-accessor", folder / "g.glb"))
    p = folder / "h.npy"
    np.save(p, V)
    p.write_bytes(p.read_bytes().replace(f"({V.shape[0]}, {V.shape[1]}, 3)".encode(), f"({10 ** 9}, {V.shape[1]}, 3)".encode()))
    write_obj(folder / "h.obj", V[0], F)
    out.append(("npy-shape", p))
    # an .npz member whose header declares 10^9 frames (the zip directory holds the truth)
    import zipfile

    p = folder / "i.npz"
    np.savez(p, vertices=V, faces=F)
    with zipfile.ZipFile(p) as z:
        members = {n: z.read(n) for n in z.namelist()}
    members["vertices.npy"] = members["vertices.npy"].replace(
        f"({V.shape[0]}, {V.shape[1]}, 3)".encode(), f"({10 ** 9}, {V.shape[1]}, 3)".encode())
    with zipfile.ZipFile(p, "w") as z:
        for n, data in members.items():
            z.writestr(n, data)
    out.append(("npz-member", p))
    return out


def test_inputs_that_declare_more_than_they_hold_fail_within_the_baseline(tmp_path, baseline_kb):
    for name, path in liars(tmp_path / "in"):
        size_kb = sum(f.stat().st_size for f in ([path] if path.is_file() else path.iterdir())) // 1024 + 1
        limit = baseline_kb + 4 * size_kb + 16 * 1024  # 16 MB for the noise of a run
        r = run_limited(["segment", path, "--out", tmp_path / f"out-{name}", "--quiet"], limit)
        lines = [line for line in r.stderr.splitlines() if not line.startswith("VmPeak")]
        assert r.returncode == 2 and len(lines) == 1, (name, r.returncode, r.stderr[-2000:])
        assert "rigidseg: error:" in lines[0] and "MemoryError" not in r.stderr and "bad_alloc" not in r.stderr, name
        assert not (tmp_path / f"out-{name}").exists()


def test_a_result_that_declares_a_million_frames_fails_within_the_baseline(tmp_path, baseline_kb):
    """A summary.json naming 10^6 frames that labels.npz does not hold."""
    from rigidseg import cli

    V, F = boxes(6)
    frames = frames_folder(tmp_path / "seq", V, F)
    assert cli.main(["segment", str(frames), "--out", str(tmp_path / "r"), "--quiet"]) == 0
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    summary["frames"] = [f"k{i}" for i in range(10 ** 6)]
    summary["num_clusters"] = [1] * 10 ** 6
    (tmp_path / "r" / "summary.json").write_text(json.dumps(summary))
    size_kb = sum(f.stat().st_size for f in (tmp_path / "r").iterdir()) // 1024 + 1
    r = run_limited(["view", tmp_path / "r", "--out", tmp_path / "v.html"], baseline_kb + 4 * size_kb + 16 * 1024)
    lines = [line for line in r.stderr.splitlines() if not line.startswith("VmPeak")]
    assert r.returncode == 2 and len(lines) == 1 and "has no labels" in lines[0], r.stderr[-2000:]


def test_no_room_for_the_tracked_positions_is_a_one_line_error(monkeypatch, tmp_path):
    """The tracked points' file reserves its blocks first: a full temporary disk is an
    error naming the folder and the size, before any work, not a SIGBUS later."""
    import errno
    import os

    import rigidseg
    from rigidseg.datasets import remesh
    from rigidseg.errors import InputError
    from rigidseg.datasets.synthetic import articulated_figure

    def full(fd, offset, length):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(os, "posix_fallocate", full, raising=False)
    monkeypatch.setenv("TMPDIR", str(tmp_path))
    import tempfile
    monkeypatch.setattr(tempfile, "tempdir", None)
    fig = articulated_figure(num_vertices=300, num_frames=3, seed=1)
    frames = [remesh.retriangulate(v, fig.faces, 280 + 20 * k, seed=k) for k, v in enumerate(fig.vertices)]
    with pytest.raises(InputError, match=r"no room for the tracked positions \(\d+ MB\).*TMPDIR") as info:
        rigidseg.segment([(f.vertices, f.faces) for f in frames], sequence="unconstrained", window=3)
    assert "\n" not in str(info.value)
    assert list(tmp_path.iterdir()) == []  # nothing left behind
