// The page of `mocha view`: BVH motions (three.js's BVHLoader) side by side or overlaid, on one
// timeline in seconds (each motion shows its own frame at that time, so files at different rates
// stay in step; a shorter one holds its last frame), with orbit and follow cameras, a ground grid
// and optional foot-contact marks. The data block (script#mocha-data, written by
// src/mocha/view/page.cpp) holds the files' text and what the C++ reader found in them.
//
// Test hook: window.mochaViewer (motions loaded, their frame counts, and for a frame the world
// and screen positions of every joint, as drawn). Headless capture (data.capture, written for
// `mocha render` and tests/view/render_test.cpp by src/mocha/view/render.cpp): once loaded the
// page draws the frames asked for itself, labels included, and leaves them in the document as PNG
// data URLs (pre#mocha-capture, one a line, after a line of JSON: what was loaded, the camera,
// the joints at the probe times, how much of each frame is not background).
import * as THREE from 'three';
import { BVHLoader } from 'three/addons/loaders/BVHLoader.js';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';

const started = performance.now();  // ms since the page was asked for
const data = JSON.parse(document.getElementById('mocha-data').textContent);
const palette = [0x2b6cb0, 0xc05621, 0x2f855a, 0x9b2c2c, 0x6b46c1, 0x975a16];

const canvas = document.getElementById('view');
const renderer = new THREE.WebGLRenderer({ canvas, antialias: true, preserveDrawingBuffer: true });
renderer.setPixelRatio(window.devicePixelRatio || 1);
const scene = new THREE.Scene();
scene.background = new THREE.Color(0xf5f5f2);
scene.add(new THREE.HemisphereLight(0xffffff, 0x8d8d8d, 2.2));
const sun = new THREE.DirectionalLight(0xffffff, 1.6);
sun.position.set(3, 6, 4);
scene.add(sun);
const camera = new THREE.PerspectiveCamera(40, 1, 0.05, 500);
const controls = new OrbitControls(camera, canvas);
controls.enableDamping = false;

// ---- motions -------------------------------------------------------------------------------
// Each motion: its bones (BVHLoader's, in file units, under a group scaled to metres and moved to
// its lane), per-bone keyframe values sampled by frame index, and meshes for joints and bones.
const jointGeometry = new THREE.SphereGeometry(1, 12, 8);
const boneGeometry = new THREE.CylinderGeometry(1, 1, 1, 8, 1);
boneGeometry.translate(0, 0.5, 0);  // from the parent joint (y = 0) to the child (y = 1)

// BVHLoader names its tracks "<joint>.position" and "<joint>.quaternion" (every joint has both:
// the position is the OFFSET plus the file's position channels, zero where it has none).
function parseTrackName(name) {
  const dot = name.lastIndexOf('.');
  const property = name.slice(dot + 1);
  return dot > 0 && (property === 'position' || property === 'quaternion') ? { bone: name.slice(0, dot), property } : null;
}

function loadMotion(spec, index) {
  const result = new BVHLoader().parse(spec.bvh);
  const bones = result.skeleton.bones;
  const byName = new Map(bones.filter((b) => b.name !== 'ENDSITE').map((b) => [b.name, b]));
  const tracks = [];
  let frames = 1;
  const positioned = new Set(spec.positioned || []);
  for (const track of result.clip.tracks) {
    const t = parseTrackName(track.name);
    if (!t || !byName.has(t.bone)) continue;
    const bone = byName.get(t.bone);
    let values = track.values;
    if (t.property === 'position' && positioned.has(t.bone)) {
      // Position channels are the joint's translation (mocha's and Blender's reading), not an
      // addition to its OFFSET (BVHLoader's): take the OFFSET (the bone's rest position) out.
      values = Float32Array.from(values, (v, k) => v - bone.position.getComponent(k % 3));
    }
    tracks.push({ bone, property: t.property, values, size: track.getValueSize() });
    frames = Math.max(frames, track.times.length);
  }
  const group = new THREE.Group();
  group.scale.setScalar(spec.metres_per_unit);
  group.add(bones[0]);
  scene.add(group);
  const color = new THREE.Color(palette[index % palette.length]);
  const material = new THREE.MeshStandardMaterial({ color, roughness: 0.6, metalness: 0.0 });
  const radius = 0.025;  // metres
  const joints = bones.map(() => {
    const mesh = new THREE.Mesh(jointGeometry, material);
    mesh.scale.setScalar(radius * 1.25);
    scene.add(mesh);
    return mesh;
  });
  // A joint with position channels of its own (below the root) is not held by a bone: no link.
  const loose = new Set(spec.loose || []);
  const links = [];
  bones.forEach((b, i) => {
    const p = bones.indexOf(b.parent);
    if (p < 0 || loose.has(b.name)) return;
    const mesh = new THREE.Mesh(boneGeometry, material);
    scene.add(mesh);
    links.push({ parent: p, child: i, mesh });
  });
  // Joints on no bone (a ground-level root above loose hips) are not drawn or framed.
  const linked = new Set(links.flatMap((l) => [l.parent, l.child]));
  const shown = bones.map((_, i) => linked.size === 0 || linked.has(i));
  joints.forEach((mesh, i) => { mesh.visible = shown[i]; });
  const contactMarks = [0, 1].map(() => {
    const mark = new THREE.Mesh(new THREE.RingGeometry(0.04, 0.07, 24), new THREE.MeshBasicMaterial({ color, side: THREE.DoubleSide }));
    mark.rotation.x = -Math.PI / 2;
    mark.visible = false;
    scene.add(mark);
    return mark;
  });
  const label = document.createElement('div');
  label.className = 'label';
  label.textContent = spec.name;
  label.style.color = '#' + color.getHexString();
  document.getElementById('labels').appendChild(label);
  return {
    name: spec.name, frames, frameTime: spec.frame_time, bones, tracks, group, joints, links, label, shown,
    toes: (spec.toes || []).map((n) => bones.findIndex((b) => b.name === n)), contactMarks, toeCache: new Map(), world: bones.map(() => new THREE.Vector3()),
  };
}

const motions = data.motions.map(loadMotion);
const loaded = performance.now();
const duration = Math.max(...motions.map((m) => (m.frames - 1) * m.frameTime), 0);
const frameTime = Math.min(...motions.map((m) => m.frameTime));

// Lanes: side by side along x, as far apart as the widest motion needs; overlaid: all at 0.
function laneOffsets() {
  if (data.overlay) return motions.map(() => 0);
  let widest = 0.8;
  for (const m of motions) {
    setFrame(m, 0);
    m.group.position.set(0, 0, 0);
    m.group.updateMatrixWorld(true);
    const box = new THREE.Box3();
    m.bones.forEach((b, i) => { if (m.shown[i]) box.expandByPoint(b.getWorldPosition(new THREE.Vector3())); });
    widest = Math.max(widest, box.max.x - box.min.x + 0.6, (box.max.y - box.min.y) * 0.6);
  }
  return motions.map((_, i) => (i - (motions.length - 1) / 2) * widest);
}

function setFrame(m, f) {
  for (const t of m.tracks) {
    const o = f * t.size;
    if (t.property === 'position') t.bone.position.fromArray(t.values, o);
    else t.bone.quaternion.fromArray(t.values, o);
  }
}

// Each motion's start (the mean of its joints on the first frame) is taken out of its lane (a
// motion that starts 3 m away still stands in its lane), horizontally only.
const lanes = laneOffsets();
const starts = motions.map((m) => {
  setFrame(m, 0);
  m.group.position.set(0, 0, 0);
  m.group.updateMatrixWorld(true);
  const c = new THREE.Vector3();
  let n = 0;
  m.bones.forEach((b, i) => { if (m.shown[i]) { c.add(b.getWorldPosition(new THREE.Vector3())); ++n; } });
  c.divideScalar(Math.max(1, n));
  return new THREE.Vector3(c.x, 0, c.z);
});
motions.forEach((m, i) => {
  m.base = new THREE.Vector3(lanes[i] - starts[i].x, 0, -starts[i].z);
  m.group.position.copy(m.base);
  // In place: the horizontal travel of the topmost joint with position channels (the hips of most
  // files; else the root) since the first frame is taken out, so each motion walks on the spot.
  const positioned = new Set(data.motions[i].positioned || []);
  m.mover = Math.max(0, m.bones.findIndex((b) => positioned.has(b.name)));
  setFrame(m, 0);
  m.group.updateMatrixWorld(true);
  m.moverStart = m.bones[m.mover].getWorldPosition(new THREE.Vector3());
});

function frameAt(m, t) {
  return Math.min(m.frames - 1, Math.max(0, Math.round(t / m.frameTime)));
}

const moved = new THREE.Vector3();
function pose(t) {
  for (const m of motions) {
    const f = frameAt(m, t);
    setFrame(m, f);
    m.group.position.copy(m.base);
    m.group.updateMatrixWorld(true);
    if (ui.inPlace.checked) {
      m.bones[m.mover].getWorldPosition(moved).sub(m.moverStart);
      m.group.position.set(m.base.x - moved.x, 0, m.base.z - moved.z);
      m.group.updateMatrixWorld(true);
    }
    m.bones.forEach((b, i) => b.getWorldPosition(m.world[i]));
    m.joints.forEach((mesh, i) => mesh.position.copy(m.world[i]));
    for (const l of m.links) {
      const a = m.world[l.parent], b = m.world[l.child];
      const d = new THREE.Vector3().subVectors(b, a);
      const len = d.length();
      l.mesh.visible = len > 1e-4;
      if (!l.mesh.visible) continue;
      l.mesh.position.copy(a);
      l.mesh.scale.set(0.018, len, 0.018);
      l.mesh.quaternion.setFromUnitVectors(new THREE.Vector3(0, 1, 0), d.divideScalar(len));
    }
    // Foot contacts: a toe within 5 cm of the ground and slower than 0.3 m/s between the frame
    // before and this one (its travel included when shown in place).
    if (ui.contacts.checked && m.toes.length === 2 && m.toes[0] >= 0 && m.toes[1] >= 0) {
      const now = toesAt(m, f), before = f > 0 ? toesAt(m, f - 1) : null;
      m.toes.forEach((toe, s) => {
        const p = now[s], mark = m.contactMarks[s];
        const speed = before ? Math.hypot(p.x - before[s].x, p.z - before[s].z) / m.frameTime : 0;
        mark.visible = p.y < 0.05 && speed < 0.3;
        mark.position.set(m.world[toe].x, 0.002, m.world[toe].z);
      });
    } else {
      m.contactMarks.forEach((mark) => { mark.visible = false; });
    }
  }
}

// The toes' world positions at frame f without the in-place shift (cached per frame: a frame's
// contact needs the frame before too).
function toesAt(m, f) {
  let hit = m.toeCache.get(f);
  if (hit) return hit;
  const shift = m.group.position.clone();
  setFrame(m, f);
  m.group.position.copy(m.base);
  m.group.updateMatrixWorld(true);
  hit = m.toes.map((t) => m.bones[t].getWorldPosition(new THREE.Vector3()));
  m.toeCache.set(f, hit);
  m.group.position.copy(shift);
  m.group.updateMatrixWorld(true);  // the bones now hold frame f; pose() sets its own before reading them
  return hit;
}

// ---- ground, camera ------------------------------------------------------------------------
const spread = data.overlay ? 4 : Math.max(4, Math.abs(lanes[0] - lanes[lanes.length - 1]) + 4);
const gridSize = Math.max(60, Math.ceil(spread * 3));  // metres: walks stay on it
const grid = new THREE.GridHelper(gridSize, gridSize * 2, 0xb0b0b0, 0xd8d8d8);
scene.add(grid);

function centre() {
  const c = new THREE.Vector3();
  let n = 0;
  for (const m of motions) m.world.forEach((p, i) => { if (m.shown[i]) { c.add(p); ++n; } });
  return c.divideScalar(Math.max(1, n));
}

// The camera looks at every motion from the front and a little above, as close as
// their joints (and the labels above them) allow.
function frameCamera() {
  pose(ui.time);
  const box = new THREE.Box3();
  for (const m of motions) m.world.forEach((p, i) => { if (m.shown[i]) box.expandByPoint(p); });
  if (box.isEmpty()) box.set(new THREE.Vector3(-0.5, 0, -0.5), new THREE.Vector3(0.5, 1.8, 0.5));
  const c = box.getCenter(new THREE.Vector3()), size = box.getSize(new THREE.Vector3());
  const height = Math.max(size.y, 1.0) + 0.6, width = Math.max(size.x, 1.0) + 0.8;
  const t = Math.tan(THREE.MathUtils.degToRad(camera.fov / 2));
  const distance = Math.max(height / 2 / t, width / 2 / (t * camera.aspect)) + size.z / 2;
  controls.target.set(c.x, c.y + 0.1, c.z);
  camera.position.copy(controls.target).addScaledVector(new THREE.Vector3(0, 0.22, 1).normalize(), distance);
  controls.update();
  followFrom = centre();
}
let followFrom = null;  // the centre the follow camera last moved to

// ---- timeline ------------------------------------------------------------------------------
const ui = {
  play: document.getElementById('play'), scrub: document.getElementById('scrub'), speed: document.getElementById('speed'),
  loop: document.getElementById('loop'), follow: document.getElementById('follow'), contacts: document.getElementById('contacts'),
  inPlace: document.getElementById('in-place'),
  readout: document.getElementById('readout'), time: 0, playing: true,
};
ui.contacts.checked = !!data.contacts;
ui.inPlace.checked = !!data.in_place;
ui.scrub.max = String(Math.max(1, Math.round(duration / frameTime)));
ui.play.addEventListener('click', () => setPlaying(!ui.playing));
ui.scrub.addEventListener('input', () => { setPlaying(false); ui.time = Number(ui.scrub.value) * frameTime; });
window.addEventListener('keydown', (e) => {
  if (e.key === ' ') { setPlaying(!ui.playing); e.preventDefault(); }
  if (e.key === 'ArrowRight') { setPlaying(false); ui.time = Math.min(duration, ui.time + frameTime); }
  if (e.key === 'ArrowLeft') { setPlaying(false); ui.time = Math.max(0, ui.time - frameTime); }
});

function setPlaying(p) {
  ui.playing = p;
  ui.play.textContent = p ? 'Pause' : 'Play';
}

function readout() {
  const f = motions.length ? frameAt(motions[0], ui.time) : 0;
  ui.readout.textContent = `${ui.time.toFixed(3)} s / ${duration.toFixed(3)} s   frame ${f + 1} / ${motions.length ? motions[0].frames : 0}`;
  ui.scrub.value = String(Math.round(ui.time / frameTime));
}

function resize() {
  const w = canvas.clientWidth, h = canvas.clientHeight;
  if (canvas.width !== Math.floor(w * renderer.getPixelRatio()) || canvas.height !== Math.floor(h * renderer.getPixelRatio())) {
    renderer.setSize(w, h, false);
    camera.aspect = w / Math.max(1, h);
    camera.updateProjectionMatrix();
  }
}

// The follow camera: moves as the motions' centre moves, horizontally.
const followed = new THREE.Vector3();
function follow() {
  const c = centre();
  if (followFrom) {
    followed.set(c.x - followFrom.x, 0, c.z - followFrom.z);
    controls.target.add(followed);
    camera.position.add(followed);
  }
  followFrom = c;
}

let last = performance.now();
function tick(now) {
  const dt = Math.min(0.1, Math.max(0, (now - last) / 1000));
  last = now;
  if (ui.playing && duration > 0) {
    ui.time += dt * Number(ui.speed.value);
    if (ui.time > duration) {
      if (ui.loop.checked) ui.time %= duration;
      else { ui.time = duration; setPlaying(false); }
    }
  }
  pose(ui.time);
  if (ui.follow.checked) follow();
  controls.update();
  resize();
  readout();
  renderer.render(scene, camera);
  requestAnimationFrame(tick);
}

// Labels follow their motion's head on screen: where (fractions of the canvas from the top left;
// null when nothing is shown).
function labelAt(m) {
  let top = null;
  m.world.forEach((p, i) => { if (m.shown[i] && (!top || p.y > top.y)) top = p; });
  if (!top) return null;
  const s = top.clone().add(new THREE.Vector3(0, 0.25, 0)).project(camera);
  return [s.x * 0.5 + 0.5, -s.y * 0.5 + 0.5];
}
function placeLabels() {
  const rect = canvas.getBoundingClientRect();
  for (const m of motions) {
    const at = labelAt(m);
    if (!at) continue;
    m.label.style.left = `${rect.left + at[0] * rect.width}px`;
    m.label.style.top = `${rect.top + at[1] * rect.height}px`;
  }
  requestAnimationFrame(placeLabels);
}

resize();
frameCamera();
requestAnimationFrame(tick);
requestAnimationFrame(placeLabels);

// ---- test hook -----------------------------------------------------------------------------
window.mochaViewer = {
  ready: true,
  duration,
  motions: motions.map((m) => ({ name: m.name, frames: m.frames, frameTime: m.frameTime, joints: m.bones.map((b) => b.name) })),
  // Stops playback and shows time t (seconds); returns, per motion, each joint's world position
  // (metres, as drawn) and its position on the canvas (pixels from the top left).
  jointsAt(t) {
    setPlaying(false);
    ui.follow.checked = false;
    ui.time = t;
    pose(t);
    resize();
    camera.updateMatrixWorld(true);
    renderer.render(scene, camera);
    const w = canvas.clientWidth, h = canvas.clientHeight;
    return motions.map((m, i) => ({
      name: m.name, frame: frameAt(m, t), lane: [m.group.position.x, m.group.position.z],
      world: m.world.map((p) => [p.x, p.y, p.z]),
      screen: m.world.map((p) => { const s = p.clone().project(camera); return [(s.x * 0.5 + 0.5) * w, (-s.y * 0.5 + 0.5) * h]; }),
    }));
  },
};

// ---- headless capture ----------------------------------------------------------------------
// c: { width, height (pixels), start, end (seconds), fps (frames a second; 0 = no frames), follow,
// probe (times whose joints are reported) }.
function capture(c) {
  document.body.classList.add('capture');
  setPlaying(false);
  renderer.setPixelRatio(1);
  canvas.style.width = `${c.width}px`;
  canvas.style.height = `${c.height}px`;
  resize();
  ui.follow.checked = !!c.follow;
  ui.time = c.start;
  frameCamera();
  const report = { motions: window.mochaViewer.motions, duration, width: c.width, height: c.height, filled: [] };
  // Timing (bench/viewer_load_bench): when the script started and the motions were read (ms
  // since the page was asked for), and what posing and drawing one frame take at `timing` times
  // spread over the timeline (ms each).
  report.timing = { started, loaded, ready: performance.now(), pose: [], draw: [] };
  for (let i = 0; i < (c.timing || 0); ++i) {
    const t = duration * (i + 0.5) / c.timing;
    const a = performance.now();
    pose(t);
    const b = performance.now();
    renderer.render(scene, camera);
    renderer.getContext().finish();
    report.timing.pose.push(b - a);
    report.timing.draw.push(performance.now() - b);
  }
  report.joints = (c.probe || []).map((t) => window.mochaViewer.jointsAt(t));
  camera.updateMatrixWorld(true);
  report.camera = new THREE.Matrix4().multiplyMatrices(camera.projectionMatrix, camera.matrixWorldInverse).elements;
  // Each frame with its labels and title drawn in (the page's own are HTML, not in the canvas).
  const still = document.createElement('canvas');
  still.width = c.width;
  still.height = c.height;
  const g = still.getContext('2d', { willReadFrequently: true });
  const hex = scene.background.getHex();  // sRGB
  const lines = [];
  const count = c.fps > 0 ? Math.max(1, Math.round((c.end - c.start) * c.fps) + 1) : 0;
  ui.time = c.start;
  pose(ui.time);
  if (ui.follow.checked) frameCamera();
  for (let i = 0; i < count; ++i) {
    ui.time = Math.min(duration, c.start + i / c.fps);
    pose(ui.time);
    if (ui.follow.checked) follow();
    controls.update();
    renderer.render(scene, camera);
    g.drawImage(canvas, 0, 0, c.width, c.height);
    g.font = `600 ${Math.max(11, Math.round(c.height / 28))}px system-ui, sans-serif`;
    g.textAlign = 'center';
    g.textBaseline = 'bottom';
    g.lineWidth = 3;
    g.strokeStyle = '#ffffff';
    for (const m of motions) {
      const at = labelAt(m);
      if (!at) continue;
      g.fillStyle = m.label.style.color;
      g.strokeText(m.name, at[0] * c.width, at[1] * c.height);
      g.fillText(m.name, at[0] * c.width, at[1] * c.height);
    }
    if (data.title) {
      g.textAlign = 'left';
      g.textBaseline = 'top';
      g.fillStyle = '#222222';
      g.strokeText(data.title, 10, 8);
      g.fillText(data.title, 10, 8);
    }
    // Share of pixels that differ from the background (a blank frame reads 0).
    const px = g.getImageData(0, 0, c.width, c.height).data;
    const bg = [(hex >> 16) & 255, (hex >> 8) & 255, hex & 255];
    let differ = 0;
    for (let k = 0; k < px.length; k += 4)
      if (Math.abs(px[k] - bg[0]) + Math.abs(px[k + 1] - bg[1]) + Math.abs(px[k + 2] - bg[2]) > 24) ++differ;
    report.filled.push(differ / (c.width * c.height));
    lines.push(still.toDataURL('image/png'));
  }
  const out = document.createElement('pre');
  out.id = 'mocha-capture';
  out.textContent = [JSON.stringify(report), ...lines].join('\n');
  document.body.appendChild(out);
}

if (data.capture) {
  try {
    capture(data.capture);
  } catch (e) {
    const out = document.createElement('pre');
    out.id = 'mocha-capture';
    out.textContent = JSON.stringify({ error: String(e && e.stack ? e.stack : e) });
    document.body.appendChild(out);
  }
}
document.body.dataset.ready = 'true';
