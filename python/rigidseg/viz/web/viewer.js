// rigidseg's viewer: WebGL, one page, no network. The Python side (rigidseg/view.py)
// fills the JSON of #rigidseg-data; its layout is described there.
(async function () {
'use strict';
const D = JSON.parse(document.getElementById('rigidseg-data').textContent);
const el = id => document.getElementById(id);

// ---- data: base64 -> zlib (DecompressionStream) -> typed arrays
function b64bytes(s) {
  const bin = atob(s), out = new Uint8Array(bin.length);
  for (let i = 0; i < bin.length; i++) out[i] = bin.charCodeAt(i);
  return out;
}
async function inflate(s) {
  const stream = new Blob([b64bytes(s)]).stream().pipeThrough(new DecompressionStream('deflate'));
  return new Uint8Array(await new Response(stream).arrayBuffer());
}
const meshes = [];
for (const m of D.meshes) {
  const b = await inflate(m.faces);
  meshes.push({faces: new Uint32Array(b.buffer, 0, 3 * m.num_faces), nf: m.num_faces, nv: m.num_vertices});
}
const labelArrays = [];
for (const s of D.labels) { const b = await inflate(s); labelArrays.push(new Uint16Array(b.buffer, 0, b.length / 2)); }
// positions: 16-bit quantised; a frame holds its values (code 0), or the zigzag-coded
// difference from the previous frame's (1) or from their rigid prediction (2: each vertex
// moved by its cluster's motion to the next frame, computed exactly as view.py does);
// all low bytes first, then all high bytes
const LO = D.lo, RANGE = D.range;
const planes = await inflate(D.positions), total = planes.length / 2;
const M = new Float32Array((await inflate(D.motions)).buffer), P12 = 12 * D.palette.length;
const Q = new Uint16Array(total), offsets = [];
{
  let off = 0;
  D.frames.forEach((fr, i) => {
    const n = 3 * meshes[fr.mesh].nv;
    offsets.push(off);
    if (fr.code === 0) {
      for (let k = 0; k < n; k++) Q[off + k] = planes[off + k] | (planes[total + off + k] << 8);
    } else {
      const prev = offsets[i - 1], base = new Float64Array(n);
      if (fr.code === 1) {
        for (let k = 0; k < n; k++) base[k] = Q[prev + k];
      } else {
        const lab = labelArrays[D.frames[i - 1].labels], mb = fr.motion * P12;
        for (let v = 0; v < n / 3; v++) {
          const r = mb + 12 * lab[v], k = 3 * v;
          const x = LO[0] + Q[prev + k] / 65535 * RANGE[0], y = LO[1] + Q[prev + k + 1] / 65535 * RANGE[1],
            z = LO[2] + Q[prev + k + 2] / 65535 * RANGE[2];
          for (let c = 0; c < 3; c++) {
            let q = Math.floor((M[r + 4 * c] * x + M[r + 4 * c + 1] * y + M[r + 4 * c + 2] * z + M[r + 4 * c + 3] - LO[c]) /
              RANGE[c] * 65535 + 0.5);
            if (!(q >= 0)) q = 0;
            base[k + c] = Math.min(q, 65535);
          }
        }
      }
      for (let k = 0; k < n; k++) {
        const z = planes[off + k] | (planes[total + off + k] << 8);
        Q[off + k] = (base[k] + ((z >>> 1) ^ -(z & 1))) & 0xffff;
      }
    }
    off += n;
  });
}
function framePositions(i) {  // float positions of shown frame i (for normals and picking)
  const n = 3 * meshes[D.frames[i].mesh].nv, off = offsets[i], p = new Float32Array(n);
  for (let k = 0; k < n; k += 3) {
    p[k] = LO[0] + Q[off + k] / 65535 * RANGE[0];
    p[k + 1] = LO[1] + Q[off + k + 1] / 65535 * RANGE[1];
    p[k + 2] = LO[2] + Q[off + k + 2] / 65535 * RANGE[2];
  }
  return p;
}
function vertexNormals(p, mesh) {  // area-weighted, as 8-bit normalised components
  const F = mesh.faces, acc = new Float32Array(3 * mesh.nv);
  for (let t = 0; t < mesh.nf; t++) {
    const a = 3 * F[3 * t], b = 3 * F[3 * t + 1], c = 3 * F[3 * t + 2];
    const ux = p[b] - p[a], uy = p[b + 1] - p[a + 1], uz = p[b + 2] - p[a + 2];
    const vx = p[c] - p[a], vy = p[c + 1] - p[a + 1], vz = p[c + 2] - p[a + 2];
    const nx = uy * vz - uz * vy, ny = uz * vx - ux * vz, nz = ux * vy - uy * vx;
    acc[a] += nx; acc[a + 1] += ny; acc[a + 2] += nz; acc[b] += nx; acc[b + 1] += ny; acc[b + 2] += nz;
    acc[c] += nx; acc[c + 1] += ny; acc[c + 2] += nz;
  }
  const out = new Int8Array(acc.length);
  for (let k = 0; k < acc.length; k += 3) {
    const len = Math.hypot(acc[k], acc[k + 1], acc[k + 2]) || 1;
    out[k] = Math.round(127 * acc[k] / len); out[k + 1] = Math.round(127 * acc[k + 1] / len);
    out[k + 2] = Math.round(127 * acc[k + 2] / len);
  }
  return out;
}
const palette = D.palette.map(p => [parseInt(p.color.slice(1, 3), 16), parseInt(p.color.slice(3, 5), 16),
  parseInt(p.color.slice(5, 7), 16)]);

// ---- WebGL
const canvas = el('view');
const gl = canvas.getContext('webgl', {antialias: false});  // MSAA costs a software renderer (headless, VMs) most of its frame
if (!gl || !gl.getExtension('OES_element_index_uint')) throw new Error('this browser has no WebGL (with 32-bit indices)');
function shader(type, src) {
  const s = gl.createShader(type); gl.shaderSource(s, src); gl.compileShader(s);
  if (!gl.getShaderParameter(s, gl.COMPILE_STATUS)) throw new Error('shader: ' + gl.getShaderInfoLog(s));
  return s;
}
const prog = gl.createProgram();
gl.attachShader(prog, shader(gl.VERTEX_SHADER, `
attribute vec3 a_q; attribute vec3 a_n; attribute vec3 a_c; attribute float a_pal;
uniform vec3 u_lo, u_range; uniform mat4 u_mv, u_proj; uniform mat3 u_nm; uniform float u_hl;
varying vec3 v_n, v_c, v_p; varying float v_dim;
void main() {
  vec4 e = u_mv * vec4(u_lo + a_q * u_range, 1.0);
  v_p = e.xyz; v_n = u_nm * a_n; v_c = a_c;
  v_dim = (u_hl >= 0.0 && abs(a_pal - u_hl) > 0.5) ? 1.0 : 0.0;
  gl_Position = u_proj * e;
}`));
gl.attachShader(prog, shader(gl.FRAGMENT_SHADER, `
precision mediump float;
varying vec3 v_n, v_c, v_p; varying float v_dim;
void main() {
  vec3 n = normalize(v_n), v = normalize(-v_p);
  if (dot(n, v) < 0.0) n = -n;
  vec3 l = normalize(vec3(0.35, 0.55, 0.75)), h = normalize(l + v);
  vec3 c = v_c * (0.3 + 0.7 * max(dot(n, l), 0.0)) + 0.1 * pow(max(dot(n, h), 0.0), 40.0);
  if (v_dim > 0.5) c = mix(c, vec3(0.87), 0.75);
  gl_FragColor = vec4(c, 1.0);
}`));
gl.linkProgram(prog);
if (!gl.getProgramParameter(prog, gl.LINK_STATUS)) throw new Error('program: ' + gl.getProgramInfoLog(prog));
gl.useProgram(prog);
const A = {}, U = {};
for (const n of ['a_q', 'a_n', 'a_c', 'a_pal']) { A[n] = gl.getAttribLocation(prog, n); gl.enableVertexAttribArray(A[n]); }
for (const n of ['u_lo', 'u_range', 'u_mv', 'u_proj', 'u_nm', 'u_hl']) U[n] = gl.getUniformLocation(prog, n);
gl.uniform3fv(U.u_lo, LO); gl.uniform3fv(U.u_range, RANGE);
gl.enable(gl.DEPTH_TEST); gl.clearColor(1, 1, 1, 1);

function buffer(target, data) { const b = gl.createBuffer(); gl.bindBuffer(target, b); gl.bufferData(target, data, gl.STATIC_DRAW); return b; }
meshes.forEach(m => { m.index = buffer(gl.ELEMENT_ARRAY_BUFFER, m.faces); });
// GPU copies of the shown frames, made on first display and kept (about 10 bytes per
// vertex and frame): playing back uploads nothing once every frame has been seen
const frameBuffers = new Map(), labelBuffers = new Map();
const CACHE_BYTES = 512 * 1024 * 1024;
let cachedBytes = 0;
function frameBuffer(i) {
  let fb = frameBuffers.get(i);
  if (fb) return fb;
  const mesh = meshes[D.frames[i].mesh], n = 3 * mesh.nv;
  const normals = vertexNormals(framePositions(i), mesh);
  fb = {pos: buffer(gl.ARRAY_BUFFER, Q.subarray(offsets[i], offsets[i] + n)), nrm: buffer(gl.ARRAY_BUFFER, normals)};
  cachedBytes += 3 * n;
  while (cachedBytes > CACHE_BYTES && frameBuffers.size) {  // oldest first
    const [old, ob] = frameBuffers.entries().next().value;
    gl.deleteBuffer(ob.pos); gl.deleteBuffer(ob.nrm); frameBuffers.delete(old);
    cachedBytes -= 9 * meshes[D.frames[old].mesh].nv;
  }
  frameBuffers.set(i, fb);
  return fb;
}
function labelBuffer(j) {
  let lb = labelBuffers.get(j);
  if (lb) return lb;
  const lab = labelArrays[j], rgb = new Uint8Array(3 * lab.length);
  for (let v = 0; v < lab.length; v++) { const c = palette[lab[v]]; rgb[3 * v] = c[0]; rgb[3 * v + 1] = c[1]; rgb[3 * v + 2] = c[2]; }
  lb = {rgb: buffer(gl.ARRAY_BUFFER, rgb), pal: buffer(gl.ARRAY_BUFFER, lab)};
  labelBuffers.set(j, lb);
  return lb;
}

// ---- camera: orbit about a target, perspective
const upMatrix = {y: [1, 0, 0, 0, 1, 0, 0, 0, 1], z: [1, 0, 0, 0, 0, 1, 0, -1, 0], x: [0, 1, 0, 1, 0, 0, 0, 0, -1]}[D.up];
const centre = [0, 1, 2].map(c => LO[c] + 0.5 * RANGE[c]);
const radius = 0.5 * Math.hypot(RANGE[0], RANGE[1], RANGE[2]) || 1;
const FOV = 35 * Math.PI / 180;
let cam;
function resetCamera() { cam = {yaw: 0.5, pitch: 0.25, dist: 1.15 * radius / Math.sin(FOV / 2), target: centre.slice()}; }
resetCamera();
function mul3(a, b) {  // row-major 3x3 product
  const o = new Array(9);
  for (let i = 0; i < 3; i++) for (let j = 0; j < 3; j++) o[3 * i + j] = a[3 * i] * b[j] + a[3 * i + 1] * b[3 + j] + a[3 * i + 2] * b[6 + j];
  return o;
}
function rotation() {  // world -> view rotation, row-major
  const cy = Math.cos(cam.yaw), sy = Math.sin(cam.yaw), cp = Math.cos(cam.pitch), sp = Math.sin(cam.pitch);
  const ry = [cy, 0, sy, 0, 1, 0, -sy, 0, cy], rx = [1, 0, 0, 0, cp, -sp, 0, sp, cp];
  return mul3(rx, mul3(ry, upMatrix));
}
function viewMatrices() {
  const R = rotation(), t = cam.target;
  const tv = [0, 1, 2].map(i => -(R[3 * i] * t[0] + R[3 * i + 1] * t[1] + R[3 * i + 2] * t[2]));
  tv[2] -= cam.dist;
  const mv = new Float32Array([R[0], R[3], R[6], 0, R[1], R[4], R[7], 0, R[2], R[5], R[8], 0, tv[0], tv[1], tv[2], 1]);
  const aspect = canvas.width / canvas.height, f = 1 / Math.tan(FOV / 2);
  const near = Math.max(cam.dist - 2 * radius, cam.dist * 0.01), far = cam.dist + 2 * radius;
  const proj = new Float32Array([f / aspect, 0, 0, 0, 0, f, 0, 0, 0, 0, (far + near) / (near - far), -1,
    0, 0, 2 * far * near / (near - far), 0]);
  return {R, tv, mv, proj, nm: new Float32Array([R[0], R[3], R[6], R[1], R[4], R[7], R[2], R[5], R[8]])};
}
function resize() {  // HiDPI: as many pixels as the screen has
  const dpr = window.devicePixelRatio || 1;
  const w = Math.round(canvas.clientWidth * dpr), h = Math.round(canvas.clientHeight * dpr);
  if (canvas.width !== w || canvas.height !== h) { canvas.width = w; canvas.height = h; }
}

let cur = 0, highlight = -1;
function draw() {
  resize();
  gl.viewport(0, 0, canvas.width, canvas.height);
  gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
  const fr = D.frames[cur], mesh = meshes[fr.mesh], fb = frameBuffer(cur), lb = labelBuffer(fr.labels);
  const m = viewMatrices();
  gl.uniformMatrix4fv(U.u_mv, false, m.mv); gl.uniformMatrix4fv(U.u_proj, false, m.proj);
  gl.uniformMatrix3fv(U.u_nm, false, m.nm); gl.uniform1f(U.u_hl, highlight);
  gl.bindBuffer(gl.ARRAY_BUFFER, fb.pos); gl.vertexAttribPointer(A.a_q, 3, gl.UNSIGNED_SHORT, true, 0, 0);
  gl.bindBuffer(gl.ARRAY_BUFFER, fb.nrm); gl.vertexAttribPointer(A.a_n, 3, gl.BYTE, true, 0, 0);
  gl.bindBuffer(gl.ARRAY_BUFFER, lb.rgb); gl.vertexAttribPointer(A.a_c, 3, gl.UNSIGNED_BYTE, true, 0, 0);
  gl.bindBuffer(gl.ARRAY_BUFFER, lb.pal); gl.vertexAttribPointer(A.a_pal, 1, gl.UNSIGNED_SHORT, false, 0, 0);
  gl.bindBuffer(gl.ELEMENT_ARRAY_BUFFER, mesh.index);
  gl.drawElements(gl.TRIANGLES, 3 * mesh.nf, gl.UNSIGNED_INT, 0);
}

// ---- picking: the ray through a pixel against the shown frame's triangles (view space)
function pick(x, y) {  // CSS pixels from the canvas's top-left corner
  const fr = D.frames[cur], mesh = meshes[fr.mesh], p = framePositions(cur), m = viewMatrices();
  const w = canvas.clientWidth, h = canvas.clientHeight, t = Math.tan(FOV / 2);
  const dx = (2 * x / w - 1) * t * w / h, dy = (1 - 2 * y / h) * t, dz = -1;
  const n = mesh.nv, e = new Float32Array(3 * n), R = m.R;
  for (let v = 0; v < n; v++) for (let i = 0; i < 3; i++)
    e[3 * v + i] = R[3 * i] * p[3 * v] + R[3 * i + 1] * p[3 * v + 1] + R[3 * i + 2] * p[3 * v + 2] + m.tv[i];
  let best = Infinity, hit = -1, hu = 0, hv = 0;
  const F = mesh.faces;
  for (let f = 0; f < mesh.nf; f++) {  // Moller-Trumbore
    const a = 3 * F[3 * f], b = 3 * F[3 * f + 1], c = 3 * F[3 * f + 2];
    const e1x = e[b] - e[a], e1y = e[b + 1] - e[a + 1], e1z = e[b + 2] - e[a + 2];
    const e2x = e[c] - e[a], e2y = e[c + 1] - e[a + 1], e2z = e[c + 2] - e[a + 2];
    const px = dy * e2z - dz * e2y, py = dz * e2x - dx * e2z, pz = dx * e2y - dy * e2x;
    const det = e1x * px + e1y * py + e1z * pz;
    if (Math.abs(det) < 1e-12) continue;
    const tx = -e[a], ty = -e[a + 1], tz = -e[a + 2];
    const u = (tx * px + ty * py + tz * pz) / det;
    if (u < 0 || u > 1) continue;
    const qx = ty * e1z - tz * e1y, qy = tz * e1x - tx * e1z, qz = tx * e1y - ty * e1x;
    const vv = (dx * qx + dy * qy + dz * qz) / det;
    if (vv < 0 || u + vv > 1) continue;
    const dist = (e2x * qx + e2y * qy + e2z * qz) / det;
    if (dist > 0 && dist < best) { best = dist; hit = f; hu = u; hv = vv; }
  }
  if (hit < 0) return null;
  const corners = [F[3 * hit], F[3 * hit + 1], F[3 * hit + 2]], weights = [1 - hu - hv, hu, hv];
  const vertex = corners[weights.indexOf(Math.max(...weights))];
  const pal = labelArrays[fr.labels][vertex], id = D.palette[pal].id;
  const count = (fr.counts.find(c => c[0] === pal) || [pal, 0])[1];
  const r = D.plots.residual_ids.indexOf(id);
  const residual = r >= 0 ? D.plots.residuals[r][fr.index] : null;
  return {vertex, cluster: id, palette: pal, size: count, share: count / D.num_vertices, residual, frame: fr.index};
}
function showPick(info) {
  const box = el('pick');
  if (!info) { box.style.display = 'none'; return; }
  box.style.display = 'block';
  box.textContent = (info.cluster < 0 ? 'unassigned' : 'cluster ' + info.cluster) + ' (vertex ' + info.vertex + '): ' +
    info.size.toLocaleString() + ' vertices (' + (100 * info.share).toFixed(1) + '%)' +
    (info.residual === null || info.residual === undefined ? '' : ', residual ' + info.residual.toPrecision(3));
}

// ---- page: title, legend, plots
el('title').textContent = D.title;
el('info').textContent = D.mode + ' segmentation of a ' + D.sequence + ' sequence: ' + D.num_frames + ' frames, ' +
  D.num_vertices.toLocaleString() + ' vertices, ' + D.palette.length + ' cluster ids; input ' + D.source +
  (D.version ? ' (rigidseg ' + D.version + ')' : '');
for (const n of D.notes) { const d = document.createElement('div'); d.className = 'note'; d.textContent = 'Note: ' + n; el('notes').appendChild(d); }
const slider = el('slider'); slider.max = D.frames.length - 1;

function select(pal) { highlight = highlight === pal ? -1 : pal; render(); }
let legendKey = null;
function updateLegend() {
  const fr = D.frames[cur];
  if (legendKey && legendKey[0] === fr.counts && legendKey[1] === highlight) return;  // unchanged: keep the DOM
  legendKey = [fr.counts, highlight];
  el('count').textContent = fr.counts.length + ' cluster' + (fr.counts.length === 1 ? '' : 's') + ' in this frame';
  const box = el('items'); box.textContent = '';
  for (const [pal, count] of fr.counts.slice().sort((a, b) => b[1] - a[1])) {
    const item = document.createElement('div'); item.className = 'item' + (pal === highlight ? ' sel' : '');
    const sw = document.createElement('span'); sw.className = 'sw'; sw.style.background = D.palette[pal].color;
    const name = document.createElement('span'); name.textContent = D.palette[pal].id < 0 ? 'unassigned' : 'cluster ' + D.palette[pal].id;
    const c = document.createElement('span'); c.className = 'count'; c.textContent = count.toLocaleString();
    item.append(sw, name, c);
    item.addEventListener('click', () => select(pal));
    box.appendChild(item);
  }
}

const P = D.plots, plots = [];
const LEGEND_MAX = 12;  // more series than this: the selected cluster's line only, the others faint
function addPlot(title, series, opts) {
  const wrap = document.createElement('div'); wrap.className = 'plot';
  const h = document.createElement('h2'); h.textContent = title; wrap.appendChild(h);
  const cv = document.createElement('canvas'); wrap.appendChild(cv);
  const hint = document.createElement('div'); hint.className = 'hint'; wrap.appendChild(hint);
  el('plots').appendChild(wrap);
  const plot = {cv, series, hint, opts: opts || {}};
  cv.addEventListener('click', e => {
    const r = cv.getBoundingClientRect(), x = e.clientX - r.left;
    const frame = Math.round((x - 48) / (r.width - 60) * Math.max(1, D.num_frames - 1));
    let best = 0;
    D.frames.forEach((fr, i) => { if (Math.abs(fr.index - frame) < Math.abs(D.frames[best].index - frame)) best = i; });
    seek(best);
  });
  plots.push(plot);
}
const PW = 560, PH = 200, PL = 48, PR = 12, PT = 8, PB = 26;
function drawPlot(plot) {  // the lines are drawn once per highlight; a frame adds the cursor only
  const {cv} = plot, dpr = window.devicePixelRatio || 1, n = Math.max(1, D.num_frames - 1);
  if (cv.width !== PW * dpr) { cv.width = PW * dpr; cv.height = PH * dpr; }
  const key = highlight + ':' + dpr;
  if (!plot.layer || plot.key !== key) {
    plot.layer = plot.layer || document.createElement('canvas');
    plot.layer.width = cv.width; plot.layer.height = cv.height; plot.key = key;
    drawLines(plot, plot.layer.getContext('2d'), dpr);
  }
  const g = cv.getContext('2d');
  g.setTransform(1, 0, 0, 1, 0, 0); g.clearRect(0, 0, cv.width, cv.height); g.drawImage(plot.layer, 0, 0);
  g.setTransform(dpr, 0, 0, dpr, 0, 0);
  const xc = PL + (PW - PL - PR) * D.frames[cur].index / n;
  g.strokeStyle = 'rgba(0,0,0,0.55)'; g.lineWidth = 1;
  g.beginPath(); g.moveTo(xc, PT); g.lineTo(xc, PH - PB); g.stroke();
}
function drawLines(plot, g, dpr) {
  const {series, opts} = plot, W = PW, H = PH, L = PL, R = PR, T = PT, B = PB, n = Math.max(1, D.num_frames - 1);
  g.setTransform(dpr, 0, 0, dpr, 0, 0);
  const many = series.length > LEGEND_MAX && series.some(s => s.pal !== undefined);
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
  const order = series.slice().sort((a, b) => (a.pal === highlight) - (b.pal === highlight));  // selected on top
  for (const s of order) {
    const chosen = s.pal !== undefined && s.pal === highlight;
    const faded = s.pal !== undefined && ((highlight >= 0 && !chosen) || (many && !chosen));
    g.strokeStyle = faded ? '#e2e2e2' : s.color; g.lineWidth = chosen && many ? 2 : (s.width || 1.3); g.beginPath();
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
  if (series.length > 1 && !many) {  // legend, top right
    g.textAlign = 'left';
    series.forEach((s, k) => {
      const x = W - R - 64 - 66 * Math.floor(k / 6), y = T + 10 + 13 * (k % 6);
      g.fillStyle = s.color; g.fillRect(x, y - 7, 10, 8); g.fillStyle = '#444'; g.fillText(s.label, x + 13, y);
    });
  }
  plot.hint.textContent = many ? series.length + ' clusters: ' + (highlight >= 0 ? 'showing cluster ' +
    D.palette[highlight].id + ' (click it again for none)' : 'click a cluster (legend or mesh) to show its line') : '';
  for (const mk of (opts.markers || [])) {
    g.fillStyle = mk.color; g.beginPath();
    const x = X(mk.frame), y = Y(mk.y), d = mk.up ? -6 : 6;
    g.moveTo(x, y + d); g.lineTo(x - 5, y - d); g.lineTo(x + 5, y - d); g.closePath(); g.fill();
  }
}
const markers = P.events.filter(e => e.type === 'split' || e.type === 'merge').map(e => ({
  frame: Math.min(e.frame, D.num_frames - 1), y: P.num_clusters[Math.min(e.frame, D.num_frames - 1)],
  up: e.type === 'split', color: e.type === 'split' ? '#d62728' : '#1f77b4'}));
const nsplit = markers.filter(m => m.up).length, nmerge = markers.length - nsplit;
addPlot('Clusters over time (\u25b2 ' + nsplit + ' splits, \u25bc ' + nmerge + ' merges)',
  [{y: P.num_clusters, color: '#333', step: true, width: 1.6, label: 'clusters'}], {integer: true, markers});
const palOf = new Map(D.palette.map((p, i) => [p.id, i]));
addPlot('Residual rigid error of each cluster (to the next frame, model units)',
  P.residual_ids.map((id, i) => ({y: P.residuals[i], color: P.colors[i], pal: palOf.get(id), label: 'cluster ' + id})), {});
if (P.fae) addPlot('Frame assignment error against the truth', [{y: P.fae, color: '#9467bd', width: 1.6, label: 'FAE'}], {percent: true});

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
let drag = null, frameRequested = false;
function redraw() { if (!frameRequested) { frameRequested = true; requestAnimationFrame(() => { frameRequested = false; draw(); }); } }
canvas.addEventListener('contextmenu', e => e.preventDefault());
canvas.addEventListener('pointerdown', e => {
  drag = {x: e.clientX, y: e.clientY, moved: 0, pan: e.button === 2 || e.shiftKey};
  canvas.setPointerCapture(e.pointerId);
});
canvas.addEventListener('pointermove', e => {
  if (!drag) return;
  const dx = e.clientX - drag.x, dy = e.clientY - drag.y;
  drag.x = e.clientX; drag.y = e.clientY; drag.moved += Math.abs(dx) + Math.abs(dy);
  if (drag.pan) {
    const R = rotation(), s = 2 * cam.dist * Math.tan(FOV / 2) / canvas.clientHeight;
    for (let i = 0; i < 3; i++) cam.target[i] -= s * (dx * R[i] - dy * R[3 + i]);  // along the view's right and up
  } else {
    cam.yaw += dx * 0.01; cam.pitch = Math.max(-1.55, Math.min(1.55, cam.pitch + dy * 0.01));
  }
  redraw();
});
canvas.addEventListener('pointerup', e => {
  if (drag && drag.moved < 4) {
    const r = canvas.getBoundingClientRect(), info = pick(e.clientX - r.left, e.clientY - r.top);
    showPick(info);
    if (info) { highlight = info.palette; render(); }
  }
  drag = null;
});
canvas.addEventListener('dblclick', () => { resetCamera(); redraw(); });
canvas.addEventListener('wheel', e => { e.preventDefault(); cam.dist *= Math.exp(e.deltaY * 0.001); redraw(); }, {passive: false});
window.addEventListener('resize', redraw);
document.addEventListener('keydown', e => { if (e.target.tagName === 'INPUT' && e.target.type !== 'range') return;
  if (e.key === 'ArrowRight') seek(cur + 1); else if (e.key === 'ArrowLeft') seek(cur - 1);
  else if (e.key === ' ') { e.preventDefault(); el('play').click(); } });

window.rigidsegViewer = {pick, seek, select, camera: () => cam, get frame() { return cur; },
  quantised: i => Array.from(Q.subarray(offsets[i], offsets[i] + 3 * meshes[D.frames[i].mesh].nv))};
render();
document.body.setAttribute('data-rigidseg-status', 'ready');
})().catch(e => rigidsegReport(e && e.message ? e.message : e));
