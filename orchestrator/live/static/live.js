// The live page: the body's surfaces from the server's binary frames, the tool, the contact and the
// force; the pointer drives the hand. Messages: docs/live.md.
import * as THREE from 'three';
import { OrbitControls } from '/static/three/OrbitControls.js';

const POINTS = 1, TRIANGLES = 2, VISIBLE = 3, DISPLACEMENT = 4, HEADER = 20;
const HOVER = 0.003, PRESS = 0.005, PLOT_SECONDS = 10;

const live = window.live = { hello: null, state: null, frames: 0, maxForce: 0, plot: [], fps: 0, errors: [] };
const view = document.getElementById('view');
const renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
renderer.setPixelRatio(window.devicePixelRatio);
view.appendChild(renderer.domElement);
const scene = new THREE.Scene();
scene.background = new THREE.Color(0x1e2228);
const camera = new THREE.PerspectiveCamera(40, 1, 0.001, 10);
camera.up.set(0, 0, 1);
const controls = new OrbitControls(camera, renderer.domElement);
controls.enableZoom = false;  // the wheel sets the depth
controls.mouseButtons = { LEFT: null, MIDDLE: THREE.MOUSE.PAN, RIGHT: THREE.MOUSE.ROTATE };
scene.add(new THREE.HemisphereLight(0xffffff, 0x334455, 1.6));
const sun = new THREE.DirectionalLight(0xffffff, 1.4);
sun.position.set(0.3, -0.4, 1.0);
scene.add(sun);

const tool = new THREE.Mesh(new THREE.SphereGeometry(1, 20, 14), new THREE.MeshStandardMaterial({ color: 0xff4040 }));
const hand = new THREE.Mesh(new THREE.SphereGeometry(1, 12, 8),
  new THREE.MeshBasicMaterial({ color: 0xffffff, wireframe: true }));
const contact = new THREE.Mesh(new THREE.SphereGeometry(1, 12, 8), new THREE.MeshBasicMaterial({ color: 0xffee00 }));
const arrow = new THREE.ArrowHelper(new THREE.Vector3(0, 0, 1), new THREE.Vector3(), 0.01, 0xffb347);
scene.add(tool, hand, contact, arrow);
[tool, hand, contact, arrow].forEach(o => { o.visible = false; });

let meshes = [];  // per mesh of hello: { info, base, geometry, object, triangles, visible }
let outlines = [];  // per region: its outline on the parent's surface (LineSegments), the active one lit
const OUTLINE = 0x8899aa, ACTIVE = 0xffcc33;
let top = 0, size = 0.1, depth = 0, pressing = false, pointerXY = null, lastSent = 0, dirty = true;
let stateShown = true;  // whether live.state has been drawn

function resize() {
  const w = view.clientWidth, h = view.clientHeight;
  renderer.setSize(w, h);
  camera.aspect = w / h;
  camera.updateProjectionMatrix();
  dirty = true;
}
window.addEventListener('resize', resize);
resize();

function ramp(s) { return [0.27 + 0.72 * s * s, 0.2 + 0.7 * s, 0.5 - 0.35 * s]; }  // 0..1: blue, green, yellow
function largestOf(values) {
  let largest = 0;
  for (let i = 0; i < values.length; i += 3) largest = Math.max(largest, Math.hypot(values[i], values[i + 1], values[i + 2]));
  return largest;
}
function colours(values, n, largest) {  // |u| per node on the ramp, one scale for every mesh: 0 to ``largest``
  const out = new Float32Array(3 * n);
  for (let i = 0; i < n; i++) {
    const [r, g, b] = ramp(Math.min(1, Math.hypot(values[3 * i], values[3 * i + 1], values[3 * i + 2]) / largest));
    out[3 * i] = r; out[3 * i + 1] = g; out[3 * i + 2] = b;
  }
  return out;
}
let scale = 0;  // the colour scale's top, m: the largest |u| of the meshes drawn
function showScale() {
  const bar = document.getElementById('scale');
  if (!bar.style.background) {
    const stops = [0, 0.25, 0.5, 0.75, 1].map(s => `rgb(${ramp(s).map(c => Math.round(255 * c)).join(',')}) ${100 * s}%`);
    bar.style.background = `linear-gradient(to right, ${stops.join(', ')})`;
  }
  show('scale-top', `${(scale * 1e3).toFixed(scale < 1e-3 ? 3 : 2)} mm`);
}

function onHello(hello) {
  meshes.forEach(m => { if (m.object) scene.remove(m.object); m.geometry && m.geometry.dispose(); });
  meshes = hello.meshes.map(info => ({ info, base: null, geometry: new THREE.BufferGeometry(), object: null,
    triangles: null, visible: null }));
  const [lo, hi] = hello.bounds;
  top = hi[2];
  size = Math.max(hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]);
  const centre = new THREE.Vector3((lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, (lo[2] + hi[2]) / 2);
  controls.target.copy(centre);
  camera.position.set(centre.x + 0.2 * size, centre.y - 1.9 * size, centre.z + 1.5 * size);
  controls.update();
  [tool, hand, contact].forEach((o, k) => o.scale.setScalar(size * [0.03, 0.03, 0.015][k]));
  live.hello = hello;
  live.plot = [];
  outlines.forEach(o => { scene.remove(o); o.geometry.dispose(); });
  outlines = (hello.outlines || []).map(({ region, segments }) => {
    const g = new THREE.BufferGeometry();
    g.setAttribute('position', new THREE.Float32BufferAttribute(segments, 3));
    const line = new THREE.LineSegments(g, new THREE.LineBasicMaterial({ color: OUTLINE, depthTest: false }));
    line.renderOrder = 2;  // over the surface, which deforms under it
    line.userData.region = region;
    scene.add(line);
    return line;
  });
  live.outlines = outlines.length;
  live.busy = null;
  depth = 0;  // a new run starts with the tool at its hover height
  show('depth', '-');
  const units = Object.entries(hello.fmus || {}).filter(([u, f]) => f !== 'CoarseMesh' && f !== 'HapticDevice');
  show('run', `run ${(hello.run || '').split('/').pop()}${units.length ? ': ' + units.map(([u, f]) => `${u} ${f}`).join(', ') : ''}`);
  setStatus('connected', '');
  buttons(true);
  const swap = document.getElementById('swap');
  swap.disabled = !hello.can_swap;
  swap.title = hello.can_swap ? '' : 'no Cutting.fmu beside the fine units\' FMU';
}

function setIndex(m) {
  if (!m.triangles) return;
  let tris = m.triangles;
  if (m.visible) {
    const kept = [];
    for (let t = 0; t < m.visible.length; t++) if (m.visible[t]) kept.push(tris[3 * t], tris[3 * t + 1], tris[3 * t + 2]);
    tris = kept;
  }
  m.geometry.setIndex(Array.from(tris));
  m.geometry.computeVertexNormals();
}

function onBinary(buffer) {
  const head = new DataView(buffer);
  const kind = head.getUint32(0, true), k = head.getUint32(4, true), count = head.getUint32(8, true);
  const m = meshes[k];
  if (!m) return;
  if (kind === POINTS) {
    if (m.object) {  // a new mesh for this unit (a child following the active region): the old one goes
      scene.remove(m.object);
      m.geometry.dispose();
      m.geometry = new THREE.BufferGeometry();
      m.triangles = m.visible = m.pending = null;
    }
    m.base = new Float32Array(buffer, HEADER, count).slice();
    m.geometry.setAttribute('position', new THREE.BufferAttribute(m.base.slice(), 3));
    m.geometry.setAttribute('color', new THREE.BufferAttribute(colours(new Float32Array(count), count / 3, 1), 3));
    const material = new THREE.MeshStandardMaterial({ vertexColors: true, side: THREE.DoubleSide, roughness: 0.7,
      polygonOffset: !m.info.parent, polygonOffsetFactor: -1 });
    m.object = new THREE.Mesh(m.geometry, material);
    m.object.visible = m.info.parent;
    scene.add(m.object);
  } else if (kind === TRIANGLES) {
    m.triangles = new Uint32Array(buffer, HEADER, count).slice();
    setIndex(m);
  } else if (kind === VISIBLE) {
    m.visible = new Uint8Array(buffer, HEADER, count).slice();
    setIndex(m);
  } else if (kind === DISPLACEMENT && m.base) {
    m.pending = new Float32Array(buffer, HEADER, count);  // shown at the next drawing: only the newest counts
    live.frames += 1;
  }
}

function applyDisplacement(m) {  // the newest displacement frame a mesh got since the last drawing
  const u = m.pending;
  m.pending = null;
  if (!u || !m.base || u.length !== m.base.length) return false;
  const position = m.geometry.getAttribute('position');
  for (let i = 0; i < u.length; i++) position.array[i] = m.base[i] + u[i];
  position.needsUpdate = true;
  m.u = u.slice();
  m.largest = largestOf(u);
  m.geometry.computeVertexNormals();
  return true;
}
function recolour() {  // every drawn mesh on one scale, the largest of them (as deformed.png's one colour bar)
  const drawn = meshes.filter(x => x.object && x.object.visible && x.u);
  scale = Math.max(1e-3 * size, ...drawn.map(x => x.largest));  // (a floor: no colour for rounding)
  drawn.forEach(x => x.geometry.setAttribute('color', new THREE.BufferAttribute(colours(x.u, x.u.length / 3, scale), 3)));
  live.scale = scale;
  showScale();
}

function show(id, text) { document.getElementById(id).textContent = text; }
function setStatus(text, kind) { const s = document.getElementById('status'); s.textContent = text; s.className = kind; }
function buttons(enabled) {
  ['pause', 'reset', 'swap', 'stop'].forEach(id => {
    const b = document.getElementById(id);
    b.disabled = !enabled || (id === 'swap' && !(live.hello && live.hello.can_swap));
  });
}
// what a reset, a swap or a stop does, said at once: the run's results are written before the next run
// (or the end), which takes seconds, while the page has nothing new to show
const DOING = { reset: 'resetting: writing this run\'s results, then a new run starts',
  swap: 'swapping the fine units: writing this run\'s results, then a run with the others starts',
  stop: 'stopping: writing the run\'s results' };
function command(type) {
  if (DOING[type]) { live.busy = type; setStatus(DOING[type], 'off'); buttons(false); }
  send({ type });
}

function onState(s) {  // kept at once; drawn (the scene, the table, the plot) at the next drawing
  live.state = s;
  const f = s.force || [0, 0, 0];
  const magnitude = Math.hypot(f[0], f[1], f[2]);
  live.maxForce = Math.max(live.maxForce, magnitude);
  live.plot.push([s.time, magnitude, f[2]]);
  while (live.plot.length && live.plot[0][0] < s.time - PLOT_SECONDS) live.plot.shift();
  stateShown = false;
}

function showState(s) {
  const f = s.force || [0, 0, 0];
  const magnitude = Math.hypot(f[0], f[1], f[2]);
  if (s.tool) { tool.position.set(...s.tool); tool.visible = true; }
  if (s.hand) { hand.position.set(...s.hand); hand.visible = true; }
  const cp = s.contact_point;
  contact.visible = !!(s.contact && cp && cp.every(x => x !== null));
  if (contact.visible) contact.position.set(...cp);
  arrow.visible = magnitude > 1e-4 && !!s.tool;
  if (arrow.visible) {
    arrow.position.set(...s.tool);
    arrow.setDirection(new THREE.Vector3(f[0], f[1], f[2]).normalize());
    const length = size * Math.min(0.6, 0.25 * magnitude);
    arrow.setLength(length, 0.3 * length, 0.15 * length);
  }
  meshes.forEach((m, k) => { if (m.object && !m.info.parent) m.object.visible = k === s.active_mesh; });
  outlines.forEach(o => o.material.color.setHex(o.userData.region === s.active_region ? ACTIVE : OUTLINE));
  live.lit = outlines.filter(o => o.userData.region === s.active_region).map(o => o.userData.region);
  show('time', `${s.time.toFixed(2)} s`);
  show('force', `${(magnitude * 1e3).toFixed(1)} mN`);
  const c = document.getElementById('contact');
  c.textContent = s.contact ? 'yes' : 'no';
  c.className = 'n' + (s.contact ? ' contact' : '');
  show('region', s.active_region >= 0 ? `${s.active_region}` : 'none (coarse mesh)');
  show('age', s.age_ms === undefined ? '-' : `${s.age_ms.toFixed(1)} ms`);
  show('dropped', s.dropped_s === undefined ? '-' : `${s.dropped_s.toFixed(2)} s`);
  const l = s.lateness_ms;
  show('lateness', l ? `${l.p50.toFixed(2)} / ${l.p99.toFixed(2)} / ${l.max.toFixed(1)} ms` : '-');
  document.getElementById('pause').textContent = s.paused ? 'Resume' : 'Pause';
  const rows = Object.keys(s.rates).map(u => `<tr><td>${u}</td><td class="n">${
    s.rates[u] === null ? '-' : s.rates[u].toFixed(0)} (${s.nominal[u].toFixed(0)})</td></tr>`);
  document.getElementById('rates').innerHTML = rows.join('');
  drawPlot();
}

function drawPlot() {
  const canvas = document.getElementById('force-plot'), g = canvas.getContext('2d');
  const w = canvas.width, h = canvas.height;
  g.fillStyle = '#14171c'; g.fillRect(0, 0, w, h);
  if (!live.plot.length) return;
  const t1 = live.plot[live.plot.length - 1][0], t0 = t1 - PLOT_SECONDS;
  let span = 0.05;
  live.plot.forEach(p => { span = Math.max(span, 1.25 * Math.abs(p[1]), 1.25 * Math.abs(p[2])); });
  const y = v => h / 2 - (v / span) * (h / 2 - 4), x = t => ((t - t0) / PLOT_SECONDS) * w;
  g.strokeStyle = '#3a404a'; g.lineWidth = 1; g.beginPath(); g.moveTo(0, h / 2); g.lineTo(w, h / 2); g.stroke();
  [[2, '#66ccff', 4], [1, '#ffb347', 2]].forEach(([k, colour, width]) => {  // |F| over F_z (equal when pressing down)
    g.strokeStyle = colour; g.lineWidth = width; g.beginPath();
    live.plot.forEach((p, i) => (i ? g.lineTo(x(p[0]), y(p[k])) : g.moveTo(x(p[0]), y(p[k]))));
    g.stroke();
  });
  g.fillStyle = '#99a'; g.fillText(`±${span.toFixed(3)} N`, 4, 12);
}

const ws = new WebSocket(`ws://${location.host}/ws`);
ws.binaryType = 'arraybuffer';
ws.onopen = () => { setStatus('connected', ''); };
ws.onclose = () => {
  const where = live.hello && live.hello.run ? `; its results are in ${live.hello.run}` : '';
  setStatus(live.busy === 'stop' ? `stopped${where}` : `disconnected: the session ended${where}`, 'off');
  buttons(false);
  live.stopped = true;
};
ws.onmessage = (event) => {
  dirty = true;  // what it brings changes the scene: draw it at the next animation frame
  if (typeof event.data !== 'string') return onBinary(event.data);
  const message = JSON.parse(event.data);
  if (message.type === 'hello') onHello(message);
  else if (message.type === 'state') onState(message);
  else if (message.type === 'meshes') message.meshes.forEach((info, k) => { if (meshes[k]) meshes[k].info = info; });
  else if (message.type === 'error') live.errors.push(message.message);
  else if (message.type === 'busy' && DOING[message.what]) {  // how much the run has written so far
    live.busy = message.what;
    live.lastBusy = message;
    setStatus(`${DOING[message.what]} (${message.written_mb.toFixed(1)} MB so far)`, 'off');
    buttons(false);
  }
};
function send(message) { if (ws.readyState === WebSocket.OPEN) ws.send(JSON.stringify(message)); }

// the pointer: x-y where the mouse ray meets the body's top plane; z from the wheel and the button
const raycaster = new THREE.Raycaster(), plane = new THREE.Plane(new THREE.Vector3(0, 0, 1), 0), ndc = new THREE.Vector2();
function target() {
  if (!pointerXY || !live.hello) return null;
  return { x: pointerXY[0], y: pointerXY[1], z: top + HOVER - depth - (pressing ? PRESS : 0) };
}
function sendPointer(force) {
  const t = target(), now = performance.now();
  if (!t || (!force && now - lastSent < 15)) return;
  lastSent = now;
  send({ type: 'pointer', ...t });
  show('depth', `${((HOVER - depth - (pressing ? PRESS : 0)) * -1e3).toFixed(1)} mm below the top`);
}
renderer.domElement.addEventListener('pointermove', (e) => {
  const r = renderer.domElement.getBoundingClientRect();
  ndc.set(((e.clientX - r.left) / r.width) * 2 - 1, -((e.clientY - r.top) / r.height) * 2 + 1);
  raycaster.setFromCamera(ndc, camera);
  plane.constant = -top;
  const hit = new THREE.Vector3();
  if (raycaster.ray.intersectPlane(plane, hit)) {
    const [lo, hi] = live.hello ? live.hello.bounds : [[-1, -1], [1, 1]];
    const margin = 0.2 * size;
    pointerXY = [Math.min(Math.max(hit.x, lo[0] - margin), hi[0] + margin),
      Math.min(Math.max(hit.y, lo[1] - margin), hi[1] + margin)];
    sendPointer(false);
  }
});
renderer.domElement.addEventListener('pointerdown', (e) => { if (e.button === 0) { pressing = true; sendPointer(true); } });
window.addEventListener('pointerup', (e) => { if (e.button === 0) { pressing = false; sendPointer(true); } });
renderer.domElement.addEventListener('wheel', (e) => {
  e.preventDefault();
  depth = Math.min(Math.max(depth + (e.deltaY > 0 ? 0.0005 : -0.0005), 0), 0.012);
  sendPointer(true);
}, { passive: false });
document.getElementById('pause').onclick = () => send({ type: live.state && live.state.paused ? 'resume' : 'pause' });
document.getElementById('reset').onclick = () => command('reset');
document.getElementById('swap').onclick = () => command('swap');
document.getElementById('stop').onclick = () => command('stop');
window.addEventListener('keydown', (e) => {
  if (live.stopped || live.busy) return;
  if (e.key === ' ') { e.preventDefault(); document.getElementById('pause').click(); }
  if (e.key === 'r' || e.key === 'R') command('reset');
});

// Drawn once per animation frame at most, and only when something changed (a message, the camera, the
// window), with the newest of what came meanwhile: with software GL (no GPU) a drawing takes 0.1-0.3 s,
// and drawing every message (30 states and frames a second) put the page seconds behind the run.
let drawn = 0, since = performance.now();
function animate() {
  requestAnimationFrame(animate);
  let changed = meshes.map(applyDisplacement).some(x => x);
  if (!stateShown && live.state) { stateShown = true; showState(live.state); changed = true; }  // (which mesh shows)
  if (changed) recolour();
  if (controls.update() || dirty) {
    dirty = false;
    renderer.render(scene, camera);
    drawn += 1;
  }
  const now = performance.now();
  if (now - since > 1000) { live.fps = (drawn * 1000) / (now - since); show('fps', live.fps.toFixed(0)); drawn = 0; since = now; }
}
animate();
