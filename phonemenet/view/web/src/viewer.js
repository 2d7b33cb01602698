// The page `phonemenet view` serves: every panel of /api/session side by side on one canvas, one
// orbit camera for all, one clock (the speech's, when it plays), and a timeline of words and phones.
// Bundled with three.js at build time (phonemenet/view/web/build.mjs); no network at run time.
//
// window.phonemenetViewer is the page's handle for tests and scripts: ready (a promise), seek(t),
// time(), frame(), weights(panel), targetNames(panel), phoneAt(t), play(), pause(), panels.
import * as THREE from 'three';
import { GLTFLoader } from 'three/addons/loaders/GLTFLoader.js';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';

const $ = (id) => document.getElementById(id);

/** One clock for every panel: seconds, paused or running at `speed` (on the audio clock when playing speech). */
class Clock {
  constructor() {
    this.offset = 0; this.speed = 1; this.playing = false; this.t0 = 0; this.audio = null; this.source = null;
    this.duration = 0;
  }
  now() { return this.audio ? this.audio.ctx.currentTime : performance.now() / 1000; }
  time() {
    if (!this.playing) return this.offset;
    const t = this.offset + (this.now() - this.t0) * this.speed;
    if (t >= this.duration) { this.pause(this.duration); return this.duration; }
    return t;
  }
  play() {
    if (this.playing) return;
    if (this.offset >= this.duration) this.offset = 0;
    if (this.audio) {
      const { ctx, buffer } = this.audio;
      if (ctx.state === 'suspended') ctx.resume();
      this.source = ctx.createBufferSource();
      this.source.buffer = buffer;
      this.source.playbackRate.value = this.speed;
      this.source.connect(ctx.destination);
      this.source.start(0, Math.min(this.offset, buffer.duration));
    }
    this.t0 = this.now();
    this.playing = true;
  }
  pause(at) {
    const t = at !== undefined ? at : this.time();
    if (this.source) { try { this.source.stop(); } catch (e) { /* already ended */ } this.source = null; }
    this.playing = false;
    this.offset = Math.max(0, Math.min(t, this.duration));
  }
  seek(t) {
    const was = this.playing;
    this.pause(t);
    if (was) this.play();
  }
  setSpeed(s) { const was = this.playing; const t = this.time(); this.pause(t); this.speed = s; if (was) this.play(); }
  setAudio(a) { const was = this.playing; const t = this.time(); this.pause(t); this.audio = a; if (was) this.play(); }
}

class Viewer {
  constructor() {
    this.clock = new Clock();
    this.panels = [];
    this.session = null;
    this.mouth = false;
    this.renderer = new THREE.WebGLRenderer({ canvas: $('canvas'), antialias: true, preserveDrawingBuffer: true });
    this.renderer.setPixelRatio(window.devicePixelRatio || 1);
    this.renderer.setScissorTest(true);
    this.camera = new THREE.PerspectiveCamera(25, 1, 0.001, 100);
    this.controls = new OrbitControls(this.camera, $('canvas'));
    this.controls.enableDamping = false;
    this.views = { face: null, mouth: null };
    this.audioCtx = null;
    this.audioBuffers = {};
  }

  async load() {
    const res = await fetch('api/session');
    if (!res.ok) throw new Error(`api/session: HTTP ${res.status}`);
    this.session = await res.json();
    const s = this.session;
    $('title').textContent = s.title;
    document.title = `${s.title} · PhonemeNet viewer`;
    for (const w of s.warnings) { const li = document.createElement('li'); li.textContent = w; $('warnings').appendChild(li); }
    this.fps = s.fps;
    this.clock.duration = s.duration;
    const loader = new GLTFLoader();
    this.panels = s.panels.map((p) => ({ info: p, scene: null, mesh: null, mixer: null, error: null, label: null }));
    this.makeLabels();
    await Promise.all(this.panels.map((p) => this.loadPanel(loader, p)));
    this.frameCamera();
    this.makeTimeline();
    this.makeAudioChoices();
    this.bindControls();
    this.seek(0);
    const loop = () => { this.draw(); requestAnimationFrame(loop); };
    requestAnimationFrame(loop);
  }

  /** A panel's glTF: its own .glb, or (evaluation panels) a clone of the shared rig .glb whose weights
   * come as JSON [T][52] and become the clip here. */
  async panelGltf(loader, p) {
    if (p.info.glb) return loader.loadAsync(p.info.glb);
    if (!p.info.rig || !p.info.weights) throw new Error('the panel has neither a .glb nor weights on a rig');
    this.rigs = this.rigs || {};
    if (!this.rigs[p.info.rig]) this.rigs[p.info.rig] = loader.loadAsync(p.info.rig);
    const [rig, weights] = await Promise.all([this.rigs[p.info.rig],
      fetch(p.info.weights).then((r) => { if (!r.ok) throw new Error(`${p.info.weights}: HTTP ${r.status}`); return r.json(); })]);
    const scene = rig.scene.clone();  // shares the geometry; its own morph weights
    let mesh = null;
    scene.traverse((o) => { if (o.isMesh && o.morphTargetInfluences && !mesh) mesh = o; });
    if (!mesh) throw new Error('no mesh with morph targets in the rig .glb');
    const K = mesh.morphTargetInfluences.length, fps = p.info.fps;
    const times = new Float32Array(weights.length), values = new Float32Array(weights.length * K);
    weights.forEach((row, t) => {
      if (row.length !== K) throw new Error(`${p.info.weights}: frame ${t} has ${row.length} weights, the rig ${K} targets`);
      times[t] = t / fps;
      values.set(row, t * K);
    });
    const track = new THREE.NumberKeyframeTrack(`${mesh.uuid}.morphTargetInfluences`, times, values);
    return { scene, animations: [new THREE.AnimationClip(p.info.name, -1, [track])] };
  }

  async loadPanel(loader, p) {
    try {
      const gltf = await this.panelGltf(loader, p);
      const scene = new THREE.Scene();
      scene.background = new THREE.Color(0x30343b);
      scene.add(new THREE.HemisphereLight(0xffffff, 0x404040, 1.6));
      const key = new THREE.DirectionalLight(0xffffff, 1.8);
      key.position.set(0.4, 0.6, 1.0);
      scene.add(key);
      scene.add(gltf.scene);
      let mesh = null;
      gltf.scene.traverse((o) => { if (o.isMesh && o.morphTargetInfluences && !mesh) mesh = o; });
      if (!mesh) throw new Error('no mesh with morph targets in the .glb');
      // Flat shading takes its normals from the morphed positions, so the lighting follows the shapes.
      mesh.material = new THREE.MeshStandardMaterial({ color: 0xd8a48f, roughness: 0.65, flatShading: true });
      const mixer = new THREE.AnimationMixer(gltf.scene);
      if (!gltf.animations.length) throw new Error('the .glb has no animation');
      // Played once and held at its end (a repeating action would wrap its last frame to frame 0).
      const action = mixer.clipAction(gltf.animations[0]);
      action.setLoop(THREE.LoopOnce, 1);
      action.clampWhenFinished = true;
      action.play();
      Object.assign(p, { scene, mesh, mixer, action, clip: gltf.animations[0], root: gltf.scene });
    } catch (e) {
      p.error = `${p.info.glb || p.info.weights}: ${e.message || e}`;
      console.error(p.error);
    }
    this.updateLabel(p);
  }

  makeLabels() {
    const box = $('labels');
    box.innerHTML = '';
    for (const p of this.panels) {
      p.label = document.createElement('div');
      p.label.className = 'label';
      box.appendChild(p.label);
    }
  }

  updateLabel(p) {
    const i = p.info;
    const m = i.metrics ? Object.entries(i.metrics).map(([k, v]) => `${k} ${Number(v).toPrecision(4)}`).join(' · ') : '';
    p.label.innerHTML = '';
    const add = (cls, text) => { const d = document.createElement('div'); d.className = cls; d.textContent = text; p.label.appendChild(d); };
    add('name', i.name);
    add('facts', `${i.subject ? `${i.subject} · ` : ''}${i.frames} frames · ${i.fps} fps`);
    if (m) add('metrics', m);
    if (p.error) add('error', p.error);
  }

  /** The panel grid: up to 4 in a row, then rows. Rectangles in CSS pixels from the top left. */
  layout() {
    const c = $('canvas');
    const W = c.clientWidth, H = c.clientHeight, n = Math.max(1, this.panels.length);
    const cols = n <= 4 ? n : Math.ceil(Math.sqrt(n));
    const rows = Math.ceil(n / cols);
    const w = Math.floor(W / cols), h = Math.floor(H / rows);
    return this.panels.map((_, k) => ({ x: (k % cols) * w, y: Math.floor(k / cols) * h, w, h }));
  }

  frameCamera() {
    const first = this.panels.find((p) => p.mesh);
    if (!first) return;
    first.root.updateMatrixWorld(true);
    const box = new THREE.Box3().setFromObject(first.mesh);
    const center = box.getCenter(new THREE.Vector3());
    const radius = box.getSize(new THREE.Vector3()).length() / 2;
    this.views.face = { target: center.clone(), distance: radius * 2.6 };
    // The mouth: the vertices the lip shapes move most (any rig with ARKit targets), else the lower front.
    const mouth = this.mouthCenter(first) || new THREE.Vector3(center.x, box.min.y + 0.3 * (box.max.y - box.min.y), box.max.z);
    this.views.mouth = { target: mouth, distance: radius * 1.2 };
    this.applyView();
  }

  mouthCenter(p) {
    // The lip shapes (not jawOpen, which moves the chin most): their displacements weight the centroid.
    const lips = ['mouthFunnel', 'mouthPucker', 'mouthRollLower', 'mouthRollUpper', 'mouthSmileLeft',
      'mouthSmileRight', 'mouthPressLeft', 'mouthPressRight', 'mouthClose'];
    const names = this.targetNames(this.panels.indexOf(p));
    let ks = lips.map((n) => names.indexOf(n)).filter((k) => k >= 0);
    if (!ks.length && names.indexOf('jawOpen') >= 0) ks = [names.indexOf('jawOpen')];
    const geo = p.mesh.geometry;
    if (!ks.length || !geo.morphAttributes.position) return null;
    const pos = geo.attributes.position, relative = geo.morphTargetsRelative;
    let sw = 0; const c = new THREE.Vector3(), v = new THREE.Vector3(), m = new THREE.Vector3();
    for (const k of ks) {
      const d = geo.morphAttributes.position[k];
      if (!d) continue;
      for (let i = 0; i < pos.count; ++i) {
        v.fromBufferAttribute(pos, i);
        m.fromBufferAttribute(d, i);
        if (!relative) m.sub(v);
        const w = m.lengthSq();
        if (w > 0) { c.addScaledVector(v, w); sw += w; }
      }
    }
    if (!(sw > 0)) return null;
    c.multiplyScalar(1 / sw);
    return c.applyMatrix4(p.mesh.matrixWorld);
  }

  applyView() {
    const v = this.mouth ? this.views.mouth : this.views.face;
    if (!v) return;
    this.controls.target.copy(v.target);
    this.camera.position.set(v.target.x, v.target.y, v.target.z + v.distance);
    this.camera.near = v.distance / 100;
    this.camera.far = v.distance * 100;
    this.camera.updateProjectionMatrix();
    this.controls.update();
  }

  targetNames(k) {
    const p = this.panels[k];
    if (!p || !p.mesh) return [];
    const dict = p.mesh.morphTargetDictionary || {};
    const names = [];
    for (const [name, idx] of Object.entries(dict)) names[idx] = name;
    return names;
  }

  weights(k) {
    const p = this.panels[k];
    return p && p.mesh ? Array.from(p.mesh.morphTargetInfluences) : null;
  }

  tiers() { return this.session.timeline || { phones: [], words: [] }; }

  phoneAt(t) {
    const ph = this.tiers().phones;
    for (const p of ph) if (t >= p.start && t < p.end) return p;
    return ph.length && t >= ph[ph.length - 1].end ? ph[ph.length - 1] : null;
  }

  makeTimeline() {
    const D = Math.max(this.clock.duration, 1e-6);
    const fill = (el, items) => {
      el.innerHTML = '';
      for (const it of items) {
        const s = document.createElement('span');
        s.style.left = `${(100 * it.start) / D}%`;
        s.style.width = `${(100 * (it.end - it.start)) / D}%`;
        s.textContent = it.label;
        s.title = `${it.label}: ${it.start.toFixed(3)}–${it.end.toFixed(3)} s`;
        if (!it.label || it.label === 'sil' || it.label === 'sp' || it.label === 'pau') s.classList.add('silence');
        s.addEventListener('click', (e) => { e.stopPropagation(); this.pause(); this.seek(it.start); });
        el.appendChild(s);
      }
    };
    fill($('phones'), this.tiers().phones);
    fill($('words'), this.tiers().words);
    const timeAtX = (el, clientX) => {
      const r = el.getBoundingClientRect();
      return Math.max(0, Math.min(1, (clientX - r.left) / r.width)) * D;
    };
    for (const id of ['phones', 'words']) {
      const el = $(id);
      el.addEventListener('click', (e) => { this.seek(timeAtX(el, e.clientX)); });
      el.addEventListener('mousemove', (e) => {
        const t = timeAtX(el, e.clientX);
        const p = this.phoneAt(t);
        const h = $('hover');
        h.style.display = 'block';
        h.style.left = `${e.clientX - $('timeline').getBoundingClientRect().left}px`;
        h.textContent = `${p ? p.label : '—'} · ${t.toFixed(3)} s`;
        h.dataset.phone = p ? p.label : '';
        h.dataset.time = String(t);
      });
      el.addEventListener('mouseleave', () => { $('hover').style.display = 'none'; });
    }
  }

  makeAudioChoices() {
    const sel = $('audio');
    sel.innerHTML = '';
    const none = document.createElement('option');
    none.value = ''; none.textContent = 'none';
    sel.appendChild(none);
    this.panels.forEach((p, k) => {
      if (!p.info.wav) return;
      const o = document.createElement('option');
      o.value = String(k); o.textContent = p.info.name;
      sel.appendChild(o);
    });
    const first = this.panels.findIndex((p) => p.info.wav);
    sel.value = first >= 0 ? String(first) : '';
    sel.addEventListener('change', () => this.chooseAudio(sel.value));
    if (first >= 0) this.chooseAudio(String(first));
  }

  async chooseAudio(value) {
    if (value === '') { this.clock.setAudio(null); return; }
    const p = this.panels[Number(value)];
    try {
      if (!this.audioCtx) this.audioCtx = new AudioContext();
      if (!this.audioBuffers[value]) {
        const bytes = await (await fetch(p.info.wav)).arrayBuffer();
        this.audioBuffers[value] = await this.audioCtx.decodeAudioData(bytes);
      }
      this.clock.setAudio({ ctx: this.audioCtx, buffer: this.audioBuffers[value] });
    } catch (e) {
      p.error = `${p.info.wav}: ${e.message || e}`;
      this.updateLabel(p);
    }
  }

  bindControls() {
    $('play').addEventListener('click', () => (this.clock.playing ? this.pause() : this.play()));
    $('back').addEventListener('click', () => this.step(-1));
    $('forward').addEventListener('click', () => this.step(1));
    $('speed').addEventListener('change', (e) => this.clock.setSpeed(Number(e.target.value)));
    $('mouth').addEventListener('change', (e) => { this.mouth = e.target.checked; this.applyView(); });
    window.addEventListener('keydown', (e) => {
      if (e.target.tagName === 'SELECT' || e.target.tagName === 'INPUT') return;
      if (e.code === 'Space') { e.preventDefault(); this.clock.playing ? this.pause() : this.play(); }
      if (e.code === 'ArrowLeft') this.step(-1);
      if (e.code === 'ArrowRight') this.step(1);
    });
  }

  play() { this.clock.play(); $('play').textContent = 'Pause'; }
  pause() { this.clock.pause(); $('play').textContent = 'Play'; }
  step(n) { this.pause(); this.seek((Math.round(this.clock.time() * this.fps) + n) / this.fps); }
  seek(t) { this.clock.seek(Math.max(0, Math.min(t, this.clock.duration))); this.apply(this.clock.time()); }
  time() { return this.clock.time(); }
  frame() { return Math.round(this.clock.time() * this.fps); }

  /** Poses every panel at time t (each clamped to its own length). */
  apply(t) {
    for (const p of this.panels) {
      if (!p.mixer) continue;
      p.action.paused = false;  // a finished once-action pauses itself; seeking back resumes it
      p.action.enabled = true;
      p.mixer.setTime(Math.min(t, p.clip.duration));
    }
  }

  draw() {
    const t = this.clock.time();
    this.apply(t);
    const c = $('canvas');
    const W = c.clientWidth, H = c.clientHeight;
    if (c.width !== Math.floor(W * this.renderer.getPixelRatio()) || c.height !== Math.floor(H * this.renderer.getPixelRatio()))
      this.renderer.setSize(W, H, false);
    const rects = this.layout();
    this.renderer.setScissorTest(true);
    this.renderer.setClearColor(0x1d1f23);
    this.renderer.setScissor(0, 0, W, H);
    this.renderer.setViewport(0, 0, W, H);
    this.renderer.clear();
    this.panels.forEach((p, k) => {
      const r = rects[k];
      p.label.style.left = `${r.x}px`;
      p.label.style.top = `${r.y}px`;
      if (!p.scene) return;
      const y = H - r.y - r.h;  // WebGL's origin is the bottom left
      this.renderer.setViewport(r.x + 1, y + 1, r.w - 2, r.h - 2);
      this.renderer.setScissor(r.x + 1, y + 1, r.w - 2, r.h - 2);
      this.camera.aspect = (r.w - 2) / (r.h - 2);
      this.camera.updateProjectionMatrix();
      this.renderer.render(p.scene, this.camera);
    });
    // The clock, the cursor and the current phone.
    const f = Math.round(t * this.fps);
    $('clock').textContent = `${t.toFixed(3)} s · frame ${f}`;
    const tl = $('phones');
    const x = tl.offsetLeft + (tl.clientWidth * t) / Math.max(this.clock.duration, 1e-6);
    $('cursor').style.left = `${x}px`;
    const cur = this.phoneAt(t);
    if (cur !== this.shownPhone) {  // the highlight moves only when the phone changes
      this.shownPhone = cur;
      tl.querySelectorAll('span').forEach((s, k) => s.classList.toggle('current', cur === this.tiers().phones[k]));
    }
    if (!this.clock.playing) $('play').textContent = 'Play';
  }
}

const viewer = new Viewer();
window.phonemenetViewer = {
  ready: viewer.load().then(() => { document.body.dataset.ready = '1'; }).catch((e) => {
    document.body.dataset.ready = 'error';
    document.body.dataset.error = String(e.message || e);
    const li = document.createElement('li');
    li.textContent = String(e.message || e);
    $('warnings').appendChild(li);
    throw e;
  }),
  seek: (t) => viewer.seek(t),
  time: () => viewer.time(),
  duration: () => viewer.clock.duration,
  /** Seconds of the decoded speech that drives the clock (null: none chosen, or not decoded yet). */
  audioSeconds: () => (viewer.clock.audio ? viewer.clock.audio.buffer.duration : null),
  frame: () => viewer.frame(),
  weights: (k) => viewer.weights(k),
  targetNames: (k) => viewer.targetNames(k),
  phoneAt: (t) => viewer.phoneAt(t),
  play: () => viewer.play(),
  pause: () => viewer.pause(),
  render: () => viewer.draw(),
  errors: () => viewer.panels.map((p) => p.error),
  get panels() { return viewer.panels.map((p) => p.info); },
};
