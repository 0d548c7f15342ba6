// vqface browser viewer: plays a .glb written by `cli render --glb` (one morph target per
// frame) or by `cli generate` (a rig: expression morph targets, skinned joints and an
// animation; extras.vqface.rig), frame rate in extras.vqface.fps, in sync with its audio.
// No build step, no CDN.
//
// URL parameters: ?glb=PATH&audio=PATH&autoplay=1&frame=N. Files can also be picked below the canvas.
// The audio clock drives the frame when audio plays; otherwise a wall clock does. If the audio
// clock stalls (no output device, a blocked stream), the wall clock takes over from the frame
// reached, so the face never freezes.

import * as THREE from 'three';
import { GLTFLoader } from './vendor/three/examples/jsm/loaders/GLTFLoader.js';

// The play bar is built here so that every page hosting the viewer gets the same one.
document.getElementById('bar').innerHTML = `
  <button id="play" disabled>Play</button>
  <input id="scrub" type="range" min="0" max="0" value="0" disabled>
  <span id="time">–</span>
  <label>mesh <input id="pick-glb" type="file" accept=".glb"></label>
  <label>audio <input id="pick-audio" type="file" accept="audio/*"></label>`;

const canvas = document.getElementById('stage');
const playBtn = document.getElementById('play');
const scrub = document.getElementById('scrub');
const timeLabel = document.getElementById('time');
const statusEl = document.getElementById('status');

const renderer = new THREE.WebGLRenderer({ canvas, antialias: true, preserveDrawingBuffer: true });
renderer.setPixelRatio(window.devicePixelRatio || 1);
const scene = new THREE.Scene();
scene.background = new THREE.Color(0xf4f4f4);
scene.add(new THREE.HemisphereLight(0xffffff, 0x444444, 1.4));
const key = new THREE.DirectionalLight(0xffffff, 1.6);
key.position.set(-0.4, 0.6, 1.0);
scene.add(key);
const camera = new THREE.PerspectiveCamera(25, 1, 0.01, 10);

const state = { loaded: false, frames: 0, fps: 25, frame: 0, playing: false, error: null, clock: 'none' };
let mesh = null, base = null, deltas = [], audio = null, startWall = 0, startFrame = 0;
let root = null, mixer = null, jawBone = null, live = false;
let lastAudioTime = -1, lastAudioWall = 0;

function report() { statusEl.textContent = JSON.stringify(state); window.vqfaceViewer = state; }

function resize() {
  const w = canvas.clientWidth, h = canvas.clientHeight;
  renderer.setSize(w, h, false);
  camera.aspect = w / Math.max(h, 1);
  camera.updateProjectionMatrix();
}
window.addEventListener('resize', resize);

function showFrame(f) {
  if (!mesh) return;
  f = Math.max(0, Math.min(state.frames - 1, f | 0));
  if (mixer) {
    // A rig: the animation itself is sampled at the frame's time.
    mixer.setTime(f / state.fps);
    state.frame = f;
    scrub.value = f;
    timeLabel.textContent = `${(f / state.fps).toFixed(2)} s · frame ${f + 1}/${state.frames}`;
    return;
  }
  const pos = mesh.geometry.attributes.position;
  const d = deltas[f].array;
  for (let i = 0; i < base.length; i++) pos.array[i] = base[i] + d[i];
  pos.needsUpdate = true;
  mesh.geometry.computeVertexNormals();
  state.frame = f;
  scrub.value = f;
  timeLabel.textContent = `${(f / state.fps).toFixed(2)} s · frame ${f + 1}/${state.frames}`;
}

function currentFrame() {
  const now = performance.now();
  if (audio && state.clock === 'audio') {
    if (audio.currentTime !== lastAudioTime) {
      lastAudioTime = audio.currentTime;
      lastAudioWall = now;
    } else if (now - lastAudioWall > 300) {
      state.clock = 'wall (audio stalled)';
      startWall = now;
      startFrame = state.frame;
    }
    if (state.clock === 'audio') return Math.floor(audio.currentTime * state.fps);
  }
  return startFrame + Math.floor((now - startWall) / 1000 * state.fps);
}

function tick() {
  state.ticks = (state.ticks || 0) + 1;
  state.now = Math.round(performance.now());
  if (state.playing) {
    const f = currentFrame();
    if (f >= state.frames) { pause(); showFrame(state.frames - 1); }
    else if (f !== state.frame) showFrame(f);
  }
  renderer.render(scene, camera);
  report();
  requestAnimationFrame(tick);
}

async function play() {
  if (!state.loaded) return;
  if (state.frame >= state.frames - 1) showFrame(0);
  state.playing = true;
  playBtn.textContent = 'Pause';
  startWall = performance.now();
  startFrame = state.frame;
  state.clock = 'wall';
  if (audio) {
    audio.currentTime = state.frame / state.fps;
    try {
      await audio.play();
      state.clock = 'audio';
      lastAudioTime = -1;
      lastAudioWall = performance.now();
    } catch (e) {
      state.clock = 'wall (audio blocked)';
    }
  }
}

function pause() {
  state.playing = false;
  playBtn.textContent = 'Play';
  if (audio) audio.pause();
}

playBtn.addEventListener('click', () => (state.playing ? pause() : play()));
scrub.addEventListener('input', () => {
  const f = Number(scrub.value);
  showFrame(f);
  startWall = performance.now();
  startFrame = f;
  if (audio) audio.currentTime = f / state.fps;
});

function load(url, audioUrl, autoplay, firstFrame = 0) {
  new GLTFLoader().load(url, (gltf) => {
    if (root) scene.remove(root);
    let found = null;
    gltf.scene.traverse((o) => { if (o.isMesh && !found) found = o; });
    if (!found) { state.error = 'no mesh in the file'; report(); return; }
    mesh = found;
    const g = mesh.geometry;
    const x = (gltf.parser.json.extras || {}).vqface || {};
    state.fps = x.fps || 25;
    mixer = null;
    live = false;
    jawBone = gltf.scene.getObjectByName('jaw') || null;
    if (x.rig && gltf.animations.length) {
      // A rig: three.js morphs and skins on the GPU; the mixer is driven by our clock.
      mixer = new THREE.AnimationMixer(gltf.scene);
      mixer.clipAction(gltf.animations[0]).play();
      state.frames = Math.max(x.frames || 1, 1);
      if (!g.attributes.normal) g.computeVertexNormals();
      root = gltf.scene;
    } else {
      deltas = g.morphAttributes.position || [];
      // Apply frames on the CPU (with fresh normals) instead of as shader morphs.
      g.morphAttributes = {};
      mesh.morphTargetInfluences = undefined;
      mesh.updateMorphTargets();
      base = Float32Array.from(g.attributes.position.array);
      state.frames = Math.max(deltas.length, 1);
      if (!deltas.length) deltas = [{ array: new Float32Array(base.length) }];
      root = mesh;
    }
    state.rig = !!mixer;
    mesh.material.flatShading = false;
    mesh.material.side = THREE.DoubleSide;
    mesh.material.needsUpdate = true;
    scene.add(root);
    g.computeBoundingBox();
    const c = g.boundingBox.getCenter(new THREE.Vector3());
    const size = g.boundingBox.getSize(new THREE.Vector3()).length();
    camera.position.set(c.x, c.y, c.z + size * 2.2);
    camera.lookAt(c);
    scrub.max = state.frames - 1;
    scrub.disabled = false;
    playBtn.disabled = false;
    audio = audioUrl ? new Audio(audioUrl) : null;
    state.loaded = true;
    showFrame(firstFrame);
    if (autoplay) play();
    if (onLoaded) onLoaded(state);
  }, undefined, (err) => { state.error = String(err && err.message || err); report(); });
}

// Live playback (the studio's streaming mode): the rig's morph weights and jaw rotation of
// one frame at a time, as they arrive; the animation clip is set aside.
function applyRigFrame(weights, jaw, frame) {
  if (!mesh || !mesh.morphTargetInfluences) return false;
  if (mixer) { mixer.stopAllAction(); mixer = null; }
  live = true;
  pause();
  const inf = mesh.morphTargetInfluences;
  for (let i = 0; i < inf.length && i < weights.length; i++) inf[i] = weights[i];
  if (jawBone && jaw) jawBone.quaternion.set(jaw[0], jaw[1], jaw[2], jaw[3]);
  state.frame = frame;
  state.live = true;
  timeLabel.textContent = `live · frame ${frame + 1}`;
  return true;
}

let onLoaded = null;
// The studio drives the viewer through these.
window.vqfaceViewerApi = {
  load: (url, audioUrl, autoplay, cb) => { onLoaded = cb || null; load(url, audioUrl, autoplay); },
  applyRigFrame,
  state,
};

document.getElementById('pick-glb').addEventListener('change', (e) => {
  const f = e.target.files[0];
  if (f) load(URL.createObjectURL(f), audio ? audio.src : null, false);
});
document.getElementById('pick-audio').addEventListener('change', (e) => {
  const f = e.target.files[0];
  if (f) { audio = new Audio(URL.createObjectURL(f)); }
});

resize();
const params = new URLSearchParams(location.search);
if (params.get('glb')) {
  load(params.get('glb'), params.get('audio'), params.get('autoplay') === '1', Number(params.get('frame') || 0));
}
report();
requestAnimationFrame(tick);
