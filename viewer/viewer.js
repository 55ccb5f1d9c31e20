// The page of `mocha view`: BVH motions (three.js's BVHLoader) side by side or overlaid, on one
// timeline in seconds (each motion shows its own frame at that time, so files at different rates
// stay in step; a shorter one holds its last frame), with orbit and follow cameras, a ground grid
// and optional foot-contact marks. The data block (script#mocha-data, written by
// src/mocha/view/page.cpp) holds the files' text and what the C++ reader found in them.
//
// Test hook: window.mochaViewer (motions loaded, their frame counts, and for a frame the world
// and screen positions of every joint, as drawn) for tests/tools/view_test.cpp.
import * as THREE from 'three';
import { BVHLoader } from 'three/addons/loaders/BVHLoader.js';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';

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
  for (const track of result.clip.tracks) {
    const t = parseTrackName(track.name);
    if (!t || !byName.has(t.bone)) continue;
    tracks.push({ bone: byName.get(t.bone), property: t.property, values: track.values, size: track.getValueSize() });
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
    toes: spec.toes || [], contactMarks, world: bones.map(() => new THREE.Vector3()), lastToe: [null, null],
  };
}

const motions = data.motions.map(loadMotion);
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
motions.forEach((m, i) => m.group.position.set(lanes[i] - starts[i].x, 0, -starts[i].z));

function frameAt(m, t) {
  return Math.min(m.frames - 1, Math.max(0, Math.round(t / m.frameTime)));
}

function pose(t) {
  for (const m of motions) {
    const f = frameAt(m, t);
    setFrame(m, f);
    m.group.updateMatrixWorld(true);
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
    // Foot contacts: a toe within 5 cm of the ground and slower than 0.3 m/s.
    m.toes.forEach((toe, s) => {
      const mark = m.contactMarks[s];
      if (!ui.contacts.checked || toe < 0 || toe >= m.world.length) { mark.visible = false; return; }
      const p = m.world[toe];
      const prev = m.lastToe[s];
      const speed = prev && prev.f === f - 1 ? Math.hypot(p.x - prev.p.x, p.z - prev.p.z) / m.frameTime : Infinity;
      mark.visible = p.y < 0.05 && speed < 0.3;
      mark.position.set(p.x, 0.002, p.z);
      m.lastToe[s] = { f, p: p.clone() };
    });
  }
}

// ---- ground, camera ------------------------------------------------------------------------
const spread = data.overlay ? 4 : Math.max(4, Math.abs(lanes[0] - lanes[lanes.length - 1]) + 4);
const grid = new THREE.GridHelper(Math.ceil(spread * 3), Math.ceil(spread * 3) * 2, 0xb0b0b0, 0xd8d8d8);
scene.add(grid);

function centre() {
  const c = new THREE.Vector3();
  let n = 0;
  for (const m of motions) m.world.forEach((p, i) => { if (m.shown[i]) { c.add(p); ++n; } });
  return c.divideScalar(Math.max(1, n));
}

function frameCamera() {
  pose(ui.time);
  const c = centre();
  controls.target.set(c.x, 0.9, c.z);
  camera.position.set(c.x, 1.6, c.z + 1.2 * spread + 1.5);
  controls.update();
}

// ---- timeline ------------------------------------------------------------------------------
const ui = {
  play: document.getElementById('play'), scrub: document.getElementById('scrub'), speed: document.getElementById('speed'),
  loop: document.getElementById('loop'), follow: document.getElementById('follow'), contacts: document.getElementById('contacts'),
  readout: document.getElementById('readout'), time: 0, playing: true,
};
ui.contacts.checked = !!data.contacts;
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

let last = performance.now();
const followed = new THREE.Vector3();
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
  if (ui.follow.checked) {
    const c = centre();
    followed.set(c.x - controls.target.x, 0, c.z - controls.target.z);
    controls.target.add(followed);
    camera.position.add(followed);
  }
  controls.update();
  resize();
  readout();
  renderer.render(scene, camera);
  requestAnimationFrame(tick);
}

// Labels follow their motion's head on screen.
function placeLabels() {
  const rect = canvas.getBoundingClientRect();
  for (const m of motions) {
    let top = null;
    m.world.forEach((p, i) => { if (m.shown[i] && (!top || p.y > top.y)) top = p; });
    if (!top) continue;
    const s = top.clone().add(new THREE.Vector3(0, 0.25, 0)).project(camera);
    m.label.style.left = `${rect.left + (s.x * 0.5 + 0.5) * rect.width}px`;
    m.label.style.top = `${rect.top + (-s.y * 0.5 + 0.5) * rect.height}px`;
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
document.body.dataset.ready = 'true';
