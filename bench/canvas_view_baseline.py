"""The peer of bench/bench_view.py: rigidseg's viewer before WebGL (a 2D-canvas painter's
algorithm), kept unchanged but for its imports (the mesh decimation is the viewer's own) so the
bench measures both in one run.

A self-contained HTML viewer of a segmentation: one file, offline, no server.

The page holds the meshes of every frame (quantised to 16 bits, base64) and a small
hand-written canvas renderer (flat shading, painter's algorithm, drag to turn, wheel to
zoom), so it needs no CDN, no WebGL and no plotting library. It shows each frame
coloured by cluster (the colours of :func:`rigidseg.colors.cluster_colors`, the same
for an id in every frame and in the PNG/PLY outputs), play/pause, a frame slider, the
cluster count, a legend (click a cluster to highlight it), and the plots of
:mod:`rigidseg.viz.plots` (click a plot to go to a frame).

Large sequences stay usable: meshes with more than ``max_faces`` faces are decimated for
display (vertex clustering on a grid, the same for every frame of a dynamic mesh) and
sequences longer than ``max_frames`` are strided; the page says so.

Examples
--------
>>> import os, tempfile, rigidseg
>>> from rigidseg.datasets.synthetic import two_boxes
>>> from rigidseg.viz.view import write_view
>>> V, F, _ = two_boxes(num_frames=6)
>>> seg = rigidseg.segment(V, faces=F)
>>> path = write_view(seg, rigidseg.load_sequence(V, faces=F), os.path.join(tempfile.mkdtemp(), "view.html"))
>>> open(path).read().count("<script>")
2
"""
from __future__ import annotations

import base64
import html
import json
import re
from pathlib import Path
from typing import Dict, Optional, Union

import numpy as np

from rigidseg.errors import InputError
from rigidseg.colors import cluster_colors
from rigidseg.viz.view import DisplayReducer  # the same decimation as the viewer it is measured against

MAX_FACES = 20000
MAX_FRAMES = 150


def _b64(array: np.ndarray) -> str:
    return base64.b64encode(np.ascontiguousarray(array).tobytes()).decode("ascii")


def view_data(seg, sequence, truth=None, max_faces: int = MAX_FACES, max_frames: int = MAX_FRAMES,
              up: str = "y", title: Optional[str] = None) -> Dict[str, object]:
    """The JSON-ready content of the page (see :func:`build_view`)."""
    from rigidseg.viz.plots import plot_data

    if len(sequence) != len(seg):
        raise InputError(f"the sequence has {len(sequence)} frames, the result {len(seg)}")
    if up not in ("x", "y", "z"):
        raise InputError(f"up must be one of x, y, z; got {up!r}")
    if max_faces < 100 or max_frames < 1:
        raise InputError(f"max_faces must be >= 100 and max_frames >= 1, got {max_faces} and {max_frames}")
    n = len(seg)
    stride = max(1, int(np.ceil(n / max_frames)))
    shown = list(range(0, n, stride))
    if shown[-1] != n - 1 and len(shown) < max_frames:
        shown.append(n - 1)
    ids = sorted({int(c) for lab in seg.labels for c in np.unique(lab)})
    if len(ids) > 65535:
        raise InputError(f"{len(ids)} cluster ids: the viewer shows at most 65535")
    palette_index = {c: i for i, c in enumerate(ids)}
    lut_ids = np.array(ids, dtype=np.int64)
    colors = cluster_colors(lut_ids)

    meshes, frames, label_arrays, label_hash = [], [], [], {}
    reducer = None
    positions = []
    decimated_faces = []
    for k in shown:
        v, f = sequence.read(k)
        lab = np.asarray(seg.labels[k], dtype=np.int64)
        if lab.shape[0] != v.shape[0]:
            raise InputError(f"{sequence.describe(k)}: {v.shape[0]} vertices, the result labels "
                             f"{lab.shape[0]} (is it the result's input?)")
        same_mesh = reducer is not None and seg.sequence == "dynamic" and len(f) == reducer.full_faces
        if not same_mesh:
            reducer = DisplayReducer(v, f, max_faces)
            meshes.append({"faces": _b64(reducer.faces.astype("<u4")), "num_faces": int(len(reducer.faces)),
                           "num_vertices": int(reducer.count)})
            decimated_faces.append((len(f), len(reducer.faces)))
        p = reducer.positions(v)
        positions.append(p)
        pal = np.searchsorted(lut_ids, reducer.labels(lab)).astype("<u2")
        h = hash(pal.tobytes())
        if h not in label_hash:
            label_hash[h] = len(label_arrays)
            label_arrays.append(_b64(pal))
        uniq, counts = np.unique(lab, return_counts=True)
        frames.append({"index": k, "key": seg.keys[k], "mesh": len(meshes) - 1, "labels": label_hash[h],
                       "counts": [[palette_index[int(c)], int(m)] for c, m in zip(uniq, counts)]})
    allp = np.concatenate(positions)
    lo, hi = allp.min(axis=0), allp.max(axis=0)
    scale = np.where(hi > lo, (hi - lo) / 65535.0, 1.0)
    for fr, p in zip(frames, positions):
        fr["positions"] = _b64(np.round((p - lo) / scale).astype("<u2"))
    notes = []
    reduced = [(a, b) for a, b in decimated_faces if b < a]
    if reduced:
        a, b = reduced[0]
        notes.append(f"meshes decimated for display (vertex clustering): {a:,} faces shown as {b:,}"
                     + (" (first mesh)" if len(decimated_faces) > 1 else ""))
    if stride > 1:
        notes.append(f"every {stride}th frame shown: {len(shown)} of {n} frames (plots show all frames)")
    num_vertices = int(seg.labels[0].shape[0])
    return {
        "title": title or f"rigidseg: {Path(str(seg.source)).name or 'segmentation'}",
        "source": str(seg.source), "mode": seg.mode, "sequence": seg.sequence, "num_frames": n,
        "num_vertices": num_vertices, "stride": stride, "notes": notes, "up": up,
        "lo": lo.tolist(), "scale": scale.tolist(), "meshes": meshes, "labels": label_arrays,
        "frames": frames,
        "palette": [{"id": c, "color": "#%02x%02x%02x" % tuple(int(x) for x in colors[i])} for i, c in enumerate(ids)],
        "plots": plot_data(seg, truth),
        "version": getattr(seg, "version", ""),
    }


def build_view(seg, sequence, truth=None, max_faces: int = MAX_FACES, max_frames: int = MAX_FRAMES,
               up: str = "y", title: Optional[str] = None) -> str:
    """The HTML page of a segmentation, as a string.

    Parameters
    ----------
    seg : Segmentation
    sequence : MeshSequence
        The result's frames, in its order (:func:`rigidseg.io.sequence_for_result`).
    truth : array or truth.npz path, optional
        Adds the FAE plot (:func:`rigidseg.viz.plots.truth_labels`).
    max_faces : int
        Meshes with more faces are decimated for display.
    max_frames : int
        Longer sequences are strided.
    up : {"x", "y", "z"}
        The up axis of the initial view.
    """
    data = view_data(seg, sequence, truth=truth, max_faces=max_faces, max_frames=max_frames, up=up, title=title)
    try:
        payload = json.dumps(data, separators=(",", ":"), allow_nan=False)
    except ValueError:
        raise InputError("the result holds NaN or infinite values, which the page cannot show") from None
    # no '<', '>' or '&' inside the <script> element: a name such as '<!--<script>' cannot
    # end or re-open it (JSON.parse reads the \u escapes back)
    payload = payload.replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026")
    parts = {"TITLE": html.escape(str(data["title"])), "ERRORS_JS": _ERRORS_JS, "DATA": payload,
             "VIEWER_JS": _VIEWER_JS}
    # one pass over the template: substituted text is never searched for another token
    return re.sub(r"__(TITLE|ERRORS_JS|DATA|VIEWER_JS)__", lambda m: parts[m.group(1)], _TEMPLATE)


def write_view(seg, sequence, out: Union[str, Path], **options) -> Path:
    """Write :func:`build_view` to ``out`` atomically; returns the path."""
    from rigidseg.atomic import atomic_file

    page = build_view(seg, sequence, **options)
    out = Path(out)
    with atomic_file(out, "w") as fh:
        fh.write(page)
    return out


_TEMPLATE = """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>__TITLE__</title>
<style>
body{font:14px/1.4 system-ui,-apple-system,"Segoe UI",sans-serif;margin:0;color:#222;background:#fafafa}
header{padding:10px 16px;background:#fff;border-bottom:1px solid #ddd}
header h1{font-size:17px;margin:0 0 2px 0}
.info{color:#555;font-size:13px}.note{color:#8a5a00;font-size:13px}
main{display:flex;flex-wrap:wrap;gap:12px;padding:12px 16px}
#stage{background:#fff;border:1px solid #ddd;border-radius:4px}
#view{display:block;cursor:grab;touch-action:none}
.controls{display:flex;align-items:center;gap:8px;padding:6px 8px;border-top:1px solid #eee}
.controls input[type=range]{flex:1}
button{font:inherit;padding:3px 10px;min-width:64px}
#legend{background:#fff;border:1px solid #ddd;border-radius:4px;padding:8px 10px;min-width:190px;
max-height:620px;overflow:auto}
#legend h2,.plots h2{font-size:14px;margin:0 0 6px 0}
.item{display:flex;align-items:center;gap:6px;cursor:pointer;padding:1px 2px;border-radius:3px}
.item:hover{background:#f0f0f0}.item.sel{outline:2px solid #333}
.sw{width:14px;height:14px;border-radius:2px;border:1px solid rgba(0,0,0,.25)}
.count{color:#666;margin-left:auto;font-variant-numeric:tabular-nums}
.plots{display:flex;flex-wrap:wrap;gap:12px;padding:0 16px 16px}
.plot{background:#fff;border:1px solid #ddd;border-radius:4px;padding:6px 8px}
#rigidseg-errors{display:none;white-space:pre-wrap;color:#fff;background:#b00020;padding:8px 16px}
</style>
<script>__ERRORS_JS__</script>
</head><body>
<div id="rigidseg-errors"></div>
<header><h1 id="title"></h1><div class="info" id="info"></div><div id="notes"></div></header>
<main>
<div id="stage"><canvas id="view" width="800" height="560"></canvas>
<div class="controls"><button id="play">Play</button>
<input id="slider" type="range" min="0" max="0" value="0" aria-label="frame">
<span id="frame"></span>
<select id="speed" aria-label="speed"><option value="5">5 fps</option><option value="10">10 fps</option>
<option value="25" selected>25 fps</option><option value="50">50 fps</option></select></div></div>
<div id="legend"><h2 id="count"></h2><div id="items"></div></div>
</main>
<div class="plots" id="plots"></div>
<script id="rigidseg-data" type="application/json">__DATA__</script>
<script>__VIEWER_JS__</script>
</body></html>
"""

# Loaded first, in its own <script>, so that it also reports a syntax error of the viewer.
_ERRORS_JS = r"""
window.rigidsegErrors = [];
function rigidsegReport(msg) {
  window.rigidsegErrors.push(String(msg));
  var show = function () {
    var box = document.getElementById('rigidseg-errors');
    if (box) { box.style.display = 'block'; box.textContent = 'viewer error: ' + window.rigidsegErrors.join('\n'); }
    if (document.body) document.body.setAttribute('data-rigidseg-error', '1');
  };
  if (document.body) show(); else document.addEventListener('DOMContentLoaded', show);
}
window.addEventListener('error', function (e) { rigidsegReport((e.message || 'error') + ' (line ' + (e.lineno || '?') + ')'); });
window.addEventListener('unhandledrejection', function (e) { rigidsegReport('unhandled rejection: ' + e.reason); });
"""

_VIEWER_JS = r"""
(function () {
'use strict';
const D = JSON.parse(document.getElementById('rigidseg-data').textContent);
function bytes(b64) {
  const s = atob(b64), out = new Uint8Array(s.length);
  for (let i = 0; i < s.length; i++) out[i] = s.charCodeAt(i);
  return out.buffer;
}
const meshes = D.meshes.map(m => ({faces: new Uint32Array(bytes(m.faces)), nf: m.num_faces, nv: m.num_vertices}));
const labelArrays = D.labels.map(b => new Uint16Array(bytes(b)));
const posCache = new Map();
function positions(i) {
  let p = posCache.get(i);
  if (!p) {
    const q = new Uint16Array(bytes(D.frames[i].positions));
    p = new Float32Array(q.length);
    for (let k = 0; k < q.length; k += 3) {
      p[k] = D.lo[0] + q[k] * D.scale[0]; p[k + 1] = D.lo[1] + q[k + 1] * D.scale[1]; p[k + 2] = D.lo[2] + q[k + 2] * D.scale[2];
    }
    if (posCache.size > 400) posCache.delete(posCache.keys().next().value);
    posCache.set(i, p);
  }
  return p;
}
const palette = D.palette.map(p => [parseInt(p.color.slice(1, 3), 16), parseInt(p.color.slice(3, 5), 16), parseInt(p.color.slice(5, 7), 16)]);
const LEVELS = 32;
function shadeTable(dim) {
  return palette.map(c => { const row = [];
    for (let l = 0; l < LEVELS; l++) { const s = 0.35 + 0.65 * l / (LEVELS - 1);
      let r = c[0] * s, g = c[1] * s, b = c[2] * s;
      if (dim) { r = 0.25 * r + 175; g = 0.25 * g + 175; b = 0.25 * b + 175; }
      row.push('rgb(' + (r | 0) + ',' + (g | 0) + ',' + (b | 0) + ')'); }
    return row; });
}
const shades = shadeTable(false), dimmed = shadeTable(true);
let highlight = -1;

// ---- camera: world -> view with the chosen up axis
const upAxis = {x: 0, y: 1, z: 2}[D.up];
let yaw = 0.5, pitch = 0.25, zoom = 1.0;
const lo = D.lo, hi = D.lo.map((v, i) => v + 65535 * D.scale[i]);
const centre = lo.map((v, i) => 0.5 * (v + hi[i]));
const radius = 0.5 * Math.hypot(hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]) || 1;
function toUpFrame(x, y, z) {  // reorder so that the up axis is the second coordinate
  if (upAxis === 1) return [x, y, z];
  if (upAxis === 2) return [x, z, -y];
  return [y, x, -z];
}

const canvas = document.getElementById('view');
const ctx = canvas.getContext('2d');
let sx = new Float32Array(0), sy = new Float32Array(0), sz = new Float32Array(0);
let cur = 0;

function draw() {
  const fr = D.frames[cur], mesh = meshes[fr.mesh], lab = labelArrays[fr.labels];
  const p = positions(cur), nv = mesh.nv, F = mesh.faces, nf = mesh.nf;
  if (sx.length < nv) { sx = new Float32Array(nv); sy = new Float32Array(nv); sz = new Float32Array(nv); }
  const cy = Math.cos(yaw), syw = Math.sin(yaw), cp = Math.cos(pitch), sp = Math.sin(pitch);
  const W = canvas.width, H = canvas.height, f = zoom * 0.46 * Math.min(W, H) / radius;
  for (let i = 0; i < nv; i++) {
    const v = toUpFrame(p[3 * i] - centre[0], p[3 * i + 1] - centre[1], p[3 * i + 2] - centre[2]);
    const x1 = cy * v[0] + syw * v[2], z1 = -syw * v[0] + cy * v[2];
    const y2 = cp * v[1] - sp * z1, z2 = sp * v[1] + cp * z1;
    sx[i] = 0.5 * W + f * x1; sy[i] = 0.5 * H - f * y2; sz[i] = z2;
  }
  const depth = new Float32Array(nf), order = new Uint32Array(nf);
  for (let t = 0; t < nf; t++) { depth[t] = sz[F[3 * t]] + sz[F[3 * t + 1]] + sz[F[3 * t + 2]]; order[t] = t; }
  order.sort((a, b) => depth[a] - depth[b]);
  ctx.fillStyle = '#ffffff'; ctx.fillRect(0, 0, W, H);
  ctx.lineWidth = 0.6; ctx.lineJoin = 'round';
  for (let k = 0; k < nf; k++) {
    const t = order[k], a = F[3 * t], b = F[3 * t + 1], c = F[3 * t + 2];
    // normal in view space (screen x right, y up, z towards the viewer)
    const ux = sx[b] - sx[a], uy = sy[a] - sy[b], uz = (sz[b] - sz[a]) * f;
    const vx = sx[c] - sx[a], vy = sy[a] - sy[c], vz = (sz[c] - sz[a]) * f;
    const nx = uy * vz - uz * vy, ny = uz * vx - ux * vz, nz = ux * vy - uy * vx;
    const len = Math.hypot(nx, ny, nz);
    const light = len > 0 ? Math.abs(0.3 * nx + 0.45 * ny + 0.84 * nz) / len : 0.5;
    const pal = lab[a];
    const style = (highlight >= 0 && pal !== highlight ? dimmed : shades)[pal][Math.min(LEVELS - 1, (light * LEVELS) | 0)];
    ctx.fillStyle = style; ctx.strokeStyle = style;
    ctx.beginPath(); ctx.moveTo(sx[a], sy[a]); ctx.lineTo(sx[b], sy[b]); ctx.lineTo(sx[c], sy[c]); ctx.closePath();
    ctx.fill(); ctx.stroke();
  }
}

// ---- legend, labels, plots
const el = id => document.getElementById(id);
el('title').textContent = D.title;
el('info').textContent = D.mode + ' segmentation of a ' + D.sequence + ' sequence: ' + D.num_frames + ' frames, ' +
  D.num_vertices.toLocaleString() + ' vertices, ' + D.palette.length + ' cluster ids; input ' + D.source +
  (D.version ? ' (rigidseg ' + D.version + ')' : '');
for (const n of D.notes) { const d = document.createElement('div'); d.className = 'note'; d.textContent = 'Note: ' + n; el('notes').appendChild(d); }
const slider = el('slider'); slider.max = D.frames.length - 1;

function updateLegend() {
  const fr = D.frames[cur];
  el('count').textContent = fr.counts.length + ' cluster' + (fr.counts.length === 1 ? '' : 's') + ' in this frame';
  const box = el('items'); box.textContent = '';
  for (const [pal, count] of fr.counts.slice().sort((a, b) => b[1] - a[1])) {
    const item = document.createElement('div'); item.className = 'item' + (pal === highlight ? ' sel' : '');
    const sw = document.createElement('span'); sw.className = 'sw'; sw.style.background = D.palette[pal].color;
    const name = document.createElement('span'); name.textContent = D.palette[pal].id < 0 ? 'unassigned' : 'cluster ' + D.palette[pal].id;
    const c = document.createElement('span'); c.className = 'count'; c.textContent = count.toLocaleString();
    item.append(sw, name, c);
    item.addEventListener('click', () => { highlight = highlight === pal ? -1 : pal; render(); });
    box.appendChild(item);
  }
}

const P = D.plots, plots = [];
function addPlot(title, series, opts) {
  const wrap = document.createElement('div'); wrap.className = 'plot';
  const h = document.createElement('h2'); h.textContent = title; wrap.appendChild(h);
  const cv = document.createElement('canvas'); cv.width = 560; cv.height = 200; wrap.appendChild(cv);
  el('plots').appendChild(wrap);
  const plot = {cv, series, opts: opts || {}};
  cv.addEventListener('click', e => {
    const r = cv.getBoundingClientRect(), x = (e.clientX - r.left) * cv.width / r.width;
    const frame = Math.round((x - 48) / (cv.width - 60) * Math.max(1, D.num_frames - 1));
    let best = 0;
    D.frames.forEach((fr, i) => { if (Math.abs(fr.index - frame) < Math.abs(D.frames[best].index - frame)) best = i; });
    seek(best);
  });
  plots.push(plot);
}
function drawPlot(plot) {
  const {cv, series, opts} = plot, g = cv.getContext('2d'), W = cv.width, H = cv.height;
  const L = 48, R = 12, T = 8, B = 26, n = Math.max(1, D.num_frames - 1);
  let ymax = 0;
  for (const s of series) for (const y of s.y) if (y !== null && isFinite(y)) ymax = Math.max(ymax, y);
  ymax = ymax > 0 ? ymax * 1.08 : 1;
  if (opts.integer) ymax = 4 * Math.max(1, Math.ceil(ymax / 4));
  const X = i => L + (W - L - R) * i / n, Y = y => H - B - (H - T - B) * y / ymax;
  g.clearRect(0, 0, W, H); g.font = '11px sans-serif'; g.fillStyle = '#555'; g.strokeStyle = '#ddd'; g.lineWidth = 1;
  for (let k = 0; k <= 4; k++) {
    const y = ymax * k / 4; g.beginPath(); g.moveTo(L, Y(y)); g.lineTo(W - R, Y(y)); g.stroke();
    g.textAlign = 'right'; g.fillText(opts.integer ? String(Math.round(y)) : (opts.percent ? (100 * y).toFixed(1) + '%' : y.toPrecision(2)), L - 4, Y(y) + 4);
  }
  g.textAlign = 'center';
  for (let k = 0; k <= 5; k++) { const i = Math.round(n * k / 5); g.fillText(String(i), X(i), H - B + 14); }
  g.fillText('frame', (L + W - R) / 2, H - 2);
  for (const s of series) {
    const faded = highlight >= 0 && s.pal !== undefined && s.pal !== highlight;
    g.strokeStyle = faded ? '#dddddd' : s.color; g.lineWidth = s.width || 1.3; g.beginPath();
    let pen = false;
    for (let i = 0; i < s.y.length; i++) {
      const y = s.y[i];
      if (y === null || !isFinite(y)) { pen = false; continue; }
      if (!pen) { g.moveTo(X(i), Y(y)); pen = true; }
      else if (s.step) { g.lineTo(X(i), Y(s.y[i - 1])); g.lineTo(X(i), Y(y)); }
      else g.lineTo(X(i), Y(y));
    }
    g.stroke();
  }
  for (const m of (opts.markers || [])) {
    g.fillStyle = m.color; g.beginPath();
    const x = X(m.frame), y = Y(m.y), d = m.up ? -6 : 6;
    g.moveTo(x, y + d); g.lineTo(x - 5, y - d); g.lineTo(x + 5, y - d); g.closePath(); g.fill();
  }
  const xc = X(D.frames[cur].index); g.strokeStyle = 'rgba(0,0,0,0.55)'; g.lineWidth = 1;
  g.beginPath(); g.moveTo(xc, T); g.lineTo(xc, H - B); g.stroke();
}
const markers = P.events.filter(e => e.type === 'split' || e.type === 'merge').map(e => ({
  frame: Math.min(e.frame, D.num_frames - 1), y: P.num_clusters[Math.min(e.frame, D.num_frames - 1)],
  up: e.type === 'split', color: e.type === 'split' ? '#d62728' : '#1f77b4'}));
const nsplit = markers.filter(m => m.up).length, nmerge = markers.length - nsplit;
addPlot('Clusters over time (\u25b2 ' + nsplit + ' splits, \u25bc ' + nmerge + ' merges)',
  [{y: P.num_clusters, color: '#333', step: true, width: 1.6}], {integer: true, markers});
const palOf = new Map(D.palette.map((p, i) => [p.id, i]));
addPlot('Residual rigid error of each cluster (to the next frame)',
  P.residual_ids.map((id, i) => ({y: P.residuals[i], color: P.colors[i], pal: palOf.get(id)})), {});
if (P.fae) addPlot('Frame assignment error against the truth', [{y: P.fae, color: '#9467bd', width: 1.6}], {percent: true});

function render() {
  draw();
  const fr = D.frames[cur];
  el('frame').textContent = 'frame ' + fr.index + ' / ' + (D.num_frames - 1) + ' (' + fr.key + '), ' +
    D.plots.num_clusters[fr.index] + ' clusters';
  slider.value = cur;
  updateLegend();
  plots.forEach(drawPlot);
}
function seek(i) { cur = Math.max(0, Math.min(D.frames.length - 1, i)); render(); }

// ---- interaction
let playing = false, last = 0;
el('play').addEventListener('click', () => { playing = !playing; el('play').textContent = playing ? 'Pause' : 'Play';
  if (playing) { last = 0; requestAnimationFrame(tick); } });
function tick(time) {
  if (!playing) return;
  const fps = +el('speed').value / D.stride;
  if (!last || time - last >= 1000 / Math.max(fps, 0.5)) { last = time; seek((cur + 1) % D.frames.length); }
  requestAnimationFrame(tick);
}
slider.addEventListener('input', () => seek(+slider.value));
let drag = null;
canvas.addEventListener('pointerdown', e => { drag = [e.clientX, e.clientY, yaw, pitch]; canvas.setPointerCapture(e.pointerId); });
canvas.addEventListener('pointermove', e => { if (!drag) return;
  yaw = drag[2] + (e.clientX - drag[0]) * 0.01; pitch = Math.max(-1.5, Math.min(1.5, drag[3] + (e.clientY - drag[1]) * 0.01)); draw(); });
canvas.addEventListener('pointerup', () => { drag = null; });
canvas.addEventListener('wheel', e => { e.preventDefault(); zoom *= Math.exp(-e.deltaY * 0.001); draw(); }, {passive: false});
document.addEventListener('keydown', e => { if (e.target.tagName === 'INPUT' && e.target.type !== 'range') return;
  if (e.key === 'ArrowRight') seek(cur + 1); else if (e.key === 'ArrowLeft') seek(cur - 1);
  else if (e.key === ' ') { e.preventDefault(); el('play').click(); } });

render();
document.body.setAttribute('data-rigidseg-status', 'ready');
})();
"""
