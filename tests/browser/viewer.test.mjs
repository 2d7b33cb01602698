// `phonemenet view` in a real browser: Debian's headless Chromium, driven with puppeteer-core (from the
// build tree's viewer_npm/, pinned in phonemenet/view/web/package-lock.json).
//
//   node tests/browser/viewer.test.mjs            (ctest runs it as `viewer_browser`)
//   UPDATE_REFERENCE=1 node tests/browser/viewer.test.mjs   rewrites tests/data/viewer/reference.png
//
// Environment: PHONEMENET_BIN, PHONEMENET_SOURCE_DIR, PHONEMENET_VIEWER_NPM (node_modules' parent),
// PHONEMENET_CHROMIUM (default /usr/bin/chromium). Exits 77 (ctest: skipped) when Chromium is absent
// (1 when PHONEMENET_REQUIRE_DEPENDENCIES=1, as .ci/run sets).
//
// A tiny run is trained on a procedural-rig corpus and two subjects' exports (glb, wav, TextGrid) are
// served side by side. The page is checked against the files themselves: the morph weights at a time
// against the .glb's animation samples (read here, byte by byte), the phone under the cursor against
// the TextGrid (parsed here), both panels after seeking and after playing, and a screenshot against a
// reference render. Bad input: a cut .glb, a missing one, panels of different lengths, a port in use.
import { execFileSync, spawn } from 'node:child_process';
import { createRequire } from 'node:module';
import { existsSync, mkdirSync, mkdtempSync, readFileSync, rmSync, writeFileSync } from 'node:fs';
import { tmpdir } from 'node:os';
import { join, resolve } from 'node:path';
import assert from 'node:assert/strict';
import test from 'node:test';

const BIN = resolve(process.env.PHONEMENET_BIN || 'build/release/bin/phonemenet');
const SRC = resolve(process.env.PHONEMENET_SOURCE_DIR || '.');
const NPM = resolve(process.env.PHONEMENET_VIEWER_NPM || 'build/release/viewer_npm');
const CHROMIUM = process.env.PHONEMENET_CHROMIUM || '/usr/bin/chromium';
const REFERENCE = join(SRC, 'tests/data/viewer/reference.png');

if (!existsSync(CHROMIUM)) {
  // .ci/run sets PHONEMENET_REQUIRE_DEPENDENCIES=1: scripts/setup.sh installs Chromium, so a skip fails.
  const required = process.env.PHONEMENET_REQUIRE_DEPENDENCIES === '1';
  console.log(`${required ? 'FAIL (PHONEMENET_REQUIRE_DEPENDENCIES=1)' : 'SKIP'}: ${CHROMIUM} not found ` +
              '(apt install chromium; scripts/setup.sh installs it)');
  process.exit(required ? 1 : 77);
}
const puppeteer = createRequire(join(NPM, 'package.json'))('puppeteer-core');

const work = mkdtempSync(join(tmpdir(), 'phonemenet_viewer_'));
const cli = (...args) => execFileSync(BIN, ['--threads', '1', '-q', ...args], { encoding: 'utf8', stdio: ['ignore', 'pipe', 'pipe'] });
/** Runs the CLI expecting failure: its stderr. */
const cliFails = (...args) => {
  try {
    cli(...args);
  } catch (e) {
    return { code: e.status, err: String(e.stderr) };
  }
  assert.fail(`phonemenet ${args.join(' ')} succeeded`);
};

/** The .glb's weights animation, decoded from the file: {times, frames: [T][K]}. */
function glbWeights(path) {
  const b = readFileSync(path);
  assert.equal(b.toString('latin1', 0, 4), 'glTF');
  const jsonLen = b.readUInt32LE(12);
  const json = JSON.parse(b.toString('utf8', 20, 20 + jsonLen));
  const binStart = 20 + jsonLen + 8;
  const floats = (accessor) => {
    const a = json.accessors[accessor], v = json.bufferViews[a.bufferView];
    const n = a.count * { SCALAR: 1, VEC3: 3 }[a.type];
    const off = binStart + (v.byteOffset || 0) + (a.byteOffset || 0);
    return Array.from({ length: n }, (_, i) => b.readFloatLE(off + 4 * i));
  };
  const anim = json.animations[0];
  const ch = anim.channels.find((c) => c.target.path === 'weights');
  const s = anim.samplers[ch.sampler];
  const times = floats(s.input), out = floats(s.output);
  const K = out.length / times.length;
  return { times, frames: times.map((_, t) => out.slice(t * K, (t + 1) * K)) };
}

/** The phones tier of a long-format TextGrid: [{start, end, label}]. */
function textgridPhones(path) {
  const text = readFileSync(path, 'utf8');
  const tier = text.split(/item \[\d+\]:/).find((s) => /name = "phones"/.test(s));
  const out = [];
  const re = /xmin = ([\d.e+-]+)\s+xmax = ([\d.e+-]+)\s+text = "((?:[^"]|"")*)"/g;
  for (let m; (m = re.exec(tier));) out.push({ start: Number(m[1]), end: Number(m[2]), label: m[3] });
  return out;
}

/** Starts `phonemenet view ARGS --port 0`; resolves {url, proc} once it prints its URL. */
function serve(...args) {
  return new Promise((resolve, reject) => {
    const proc = spawn(BIN, ['-q', 'view', ...args, '--port', '0'], { stdio: ['ignore', 'pipe', 'pipe'] });
    let out = '', err = '';
    proc.stdout.on('data', (d) => {
      out += d;
      const line = out.split('\n')[0];
      if (out.includes('\n')) resolve({ url: JSON.parse(line).url, proc });
    });
    proc.stderr.on('data', (d) => { err += d; });
    proc.on('exit', (code) => reject(new Error(`view exited ${code}: ${err}`)));
  });
}

let browser;
const exports = join(work, 'exports');
const texts = { short: 'Bob met Pam.', long: 'Bob met Pam at the park by the pond.' };

test.before(async () => {
  cli('data', 'synth', '--out', join(work, 'corpus'), '--kind', 'multi', '--subjects', '2', '--sentences', '4',
      '--rig', 'procedural', '--rate', '30');
  // A tiny run (60 steps a stage: enough for the mouth to move), and its stage 2 trained again with
  // another seed, so that the two panels differ (else "in sync" would prove nothing).
  writeFileSync(join(work, 'tiny.yaml'), `
data: {root: ${join(work, 'corpus')}, format: arkit, rig: procedural, max_frames: 60, split_ratios: [0.5, 0.25, 0.25]}
model:
  mode: multi
  text_encoder: {d_model: 16, layers: 1, heads: 2, ffn: 32}
  vqvae: {hidden: 16, layers: 1, heads: 2, mlp: 32, face_quan_num: 2, n_embed: 16, dropout: 0.0}
  aligner: {d_model: 16, layers: 1, heads: 2, ffn: 32}
  modulation: {latent_dim: 4, mlp_hidden: 8, local_layers: 1, local_heads: 2, local_ffn: 16}
train:
  vqvae: {epochs: 40, max_steps: 60, val_every: 100, lr: 3.0e-3}
  phonemenet: {epochs: 40, max_steps: 60, val_every: 100, lr: 3.0e-3}
run: {dir: ${join(work, 'A')}, seed: 0, threads: 1}
`);
  const tiny = join(work, 'tiny.yaml');
  cli('train', '--config', tiny, '--stage', 'vqvae');
  cli('train', '--config', tiny, '--stage', 'phonemenet');
  cli('train', '--config', tiny, '--stage', 'phonemenet', '--set', `run.dir=${join(work, 'B')}`, '--set', 'run.seed=7',
      '--set', `model.vqvae_run=${join(work, 'A', 'vqvae')}`);
  mkdirSync(exports);
  for (const r of ['A', 'B'])
    cli('synthesize', '--run', join(work, r), '--text', texts.short, '--out', join(exports, r), '--formats', 'glb,wav,csv');
  cli('synthesize', '--run', join(work, 'A'), '--text', texts.long, '--out', join(work, 'longer'), '--formats', 'glb,wav');
  browser = await puppeteer.launch({
    executablePath: CHROMIUM,
    headless: true,
    args: ['--no-sandbox', '--use-angle=swiftshader', '--enable-unsafe-swiftshader', '--ignore-gpu-blocklist',
           '--autoplay-policy=no-user-gesture-required', '--font-render-hinting=none'],
  });
});

test.after(async () => {
  if (browser) await browser.close();
  rmSync(work, { recursive: true, force: true });
});

async function open(url) {
  const page = await browser.newPage();
  const errors = [];
  page.on('pageerror', (e) => errors.push(e.message));
  await page.setViewport({ width: 960, height: 640 });
  await page.goto(url);
  await page.waitForFunction(() => document.body.dataset.ready, { timeout: 60000 });
  assert.equal(await page.evaluate(() => document.body.dataset.ready), '1', await page.evaluate(() => document.body.dataset.error));
  assert.deepEqual(errors, []);
  return page;
}

test('two exports side by side: weights, phones, sync and a reference screenshot', async () => {
  const { url, proc } = await serve(exports);
  try {
    const page = await open(url);
    const panels = await page.evaluate(() => phonemenetViewer.panels.map((p) => p.name));
    assert.deepEqual(panels, ['A', 'B']);
    const want = ['A', 'B'].map((s) => glbWeights(join(exports, s, 'animation.glb')));
    const fps = 30, T = want[0].frames.length;
    assert.ok(T > 20, `${T} frames`);
    assert.equal(await page.evaluate(() => document.getElementById('warnings').children.length), 0);
    // The speech (the first panel's speech.wav) is decoded and as long as the frames.
    await page.waitForFunction(() => phonemenetViewer.audioSeconds() !== null, { timeout: 20000 });
    const speech = await page.evaluate(() => phonemenetViewer.audioSeconds());
    assert.ok(Math.abs(speech - T / fps) < 1 / fps, `speech ${speech} s for ${T} frames`);

    // The morph weights at frame k's time are the .glb's samples of frame k, in both panels.
    for (const k of [0, 7, Math.floor(T / 2), T - 1]) {
      const got = await page.evaluate((t) => { phonemenetViewer.seek(t); return [0, 1].map((i) => phonemenetViewer.weights(i)); }, k / fps);
      for (const i of [0, 1]) {
        assert.equal(got[i].length, 52);
        const d = Math.max(...got[i].map((x, j) => Math.abs(x - want[i].frames[k][j])));
        assert.ok(d < 1e-6, `panel ${i} frame ${k}: off by ${d}`);
      }
    }
    // The two runs' animations differ (else "in sync" would prove nothing).
    const diff = Math.max(...want[0].frames[10].map((x, j) => Math.abs(x - want[1].frames[10][j])));
    assert.ok(diff > 1e-3, `the panels' frame 10 differ by ${diff}`);

    // The phone under the cursor, then a click on it seeks to its start.
    const phones = textgridPhones(join(exports, 'A', 'phones.TextGrid'));
    const box = await (await page.$('#phones')).boundingBox();
    const duration = await page.evaluate(() => phonemenetViewer.duration());
    assert.ok(Math.abs(duration - T / fps) < 1e-9, `duration ${duration}`);
    for (const ph of phones.filter((p) => p.label && p.end - p.start >= 0.06)) {
      const x = box.x + (box.width * (ph.start + ph.end)) / 2 / duration;
      await page.mouse.move(x, box.y + box.height / 2);
      const hover = await page.$eval('#hover', (h) => h.dataset.phone);
      assert.equal(hover, ph.label, `hover at ${((ph.start + ph.end) / 2).toFixed(3)} s`);
    }
    const target = phones.find((p) => p.label === 'P') || phones.find((p) => p.label);
    await page.mouse.click(box.x + (box.width * (target.start + 0.01)) / duration, box.y + box.height / 2);
    const afterClick = await page.evaluate(() => phonemenetViewer.time());
    assert.ok(Math.abs(afterClick - target.start) < 1e-9, `click on ${target.label}: at ${afterClick}, its start is ${target.start}`);

    // Play, pause: both panels show the same frame (the shared clock), each its own weights.
    await page.evaluate(() => { phonemenetViewer.seek(0); phonemenetViewer.play(); });
    await new Promise((r) => setTimeout(r, 400));
    const paused = await page.evaluate(() => {
      phonemenetViewer.pause();
      const t = phonemenetViewer.time();
      phonemenetViewer.seek(Math.round(t * 30) / 30);  // onto a frame, so the samples compare exactly
      return { t, f: phonemenetViewer.frame(), w: [0, 1].map((i) => phonemenetViewer.weights(i)) };
    });
    assert.ok(paused.t > 0.1, `played for ${paused.t} s`);
    for (const i of [0, 1]) {
      const d = Math.max(...paused.w[i].map((x, j) => Math.abs(x - want[i].frames[paused.f][j])));
      assert.ok(d < 1e-6, `after playing, panel ${i} is not at frame ${paused.f} (off by ${d})`);
    }
    // Frame steps.
    await page.click('#forward');
    assert.equal(await page.evaluate(() => phonemenetViewer.frame()), paused.f + 1);
    await page.click('#back');
    await page.click('#back');
    assert.equal(await page.evaluate(() => phonemenetViewer.frame()), paused.f - 1);

    // A screenshot of frame 12 against the reference render.
    await page.evaluate(() => { phonemenetViewer.seek(12 / 30); phonemenetViewer.render(); });
    const shot = await (await page.$('#canvas')).screenshot({ type: 'png' });
    if (process.env.UPDATE_REFERENCE) {
      mkdirSync(join(SRC, 'tests/data/viewer'), { recursive: true });
      writeFileSync(REFERENCE, shot);
      console.log(`wrote ${REFERENCE}`);
    }
    writeFileSync(join(tmpdir(), 'phonemenet_viewer_shot.png'), shot);
    const cmp = await page.evaluate(async (a, b) => {
      const load = (b64) => new Promise((res, rej) => { const i = new Image(); i.onload = () => res(i); i.onerror = rej; i.src = `data:image/png;base64,${b64}`; });
      const [x, y] = await Promise.all([load(a), load(b)]);
      if (x.width !== y.width || x.height !== y.height) return { size: [x.width, x.height, y.width, y.height] };
      const px = (img) => { const c = document.createElement('canvas'); c.width = img.width; c.height = img.height; const g = c.getContext('2d'); g.drawImage(img, 0, 0); return g.getImageData(0, 0, c.width, c.height).data; };
      const p = px(x), q = px(y);
      let sum = 0, big = 0, face = 0;
      for (let i = 0; i < p.length; i += 4) {
        const d = Math.max(Math.abs(p[i] - q[i]), Math.abs(p[i + 1] - q[i + 1]), Math.abs(p[i + 2] - q[i + 2]));
        sum += d; if (d > 48) ++big;
        if (q[i] > 150 && q[i] - q[i + 2] > 40) ++face;  // skin-coloured pixels of the reference
      }
      const n = p.length / 4;
      return { mean: sum / n, big: big / n, face: face / n };
    }, shot.toString('base64'), readFileSync(REFERENCE).toString('base64'));
    assert.ok(!cmp.size, `screenshot size ${cmp.size}`);
    assert.ok(cmp.face > 0.05, `the reference shows a face (${cmp.face})`);
    assert.ok(cmp.mean < 4 && cmp.big < 0.01, `screenshot vs reference: mean difference ${cmp.mean}, ${100 * cmp.big} % of pixels off`);
    await page.close();
  } finally {
    proc.kill('SIGTERM');
  }
});

test('panels of different lengths are shown with a warning', async () => {
  const { url, proc } = await serve(join(exports, 'A'), join(work, 'longer'));
  try {
    const page = await open(url);
    const warnings = await page.$$eval('#warnings li', (l) => l.map((x) => x.textContent));
    assert.ok(warnings.some((w) => w.startsWith('frames differ between panels: A ')), warnings.join('\n'));
    assert.ok(warnings.some((w) => w.startsWith('phone timings differ')), warnings.join('\n'));
    const frames = await page.evaluate(() => phonemenetViewer.panels.map((p) => p.frames));
    assert.ok(frames[0] < frames[1]);
    // Past the shorter panel's end it holds its last frame; the longer one goes on.
    const end = glbWeights(join(exports, 'A', 'animation.glb')).frames.at(-1);
    const w = await page.evaluate((t) => { phonemenetViewer.seek(t); return phonemenetViewer.weights(0); }, (frames[1] - 1) / 30);
    assert.ok(Math.max(...w.map((x, j) => Math.abs(x - end[j]))) < 1e-6);
    await page.close();
  } finally {
    proc.kill('SIGTERM');
  }
});

test('an evaluation folder: GT and every method on its first test utterance, with its metrics', async () => {
  const evalDir = join(work, 'eval');
  cli('evaluate', '--config', join(work, 'tiny.yaml'), '--run', join(work, 'A'), '--out', evalDir, '--samples', '1');
  const view = JSON.parse(readFileSync(join(evalDir, 'view', 'view.json'), 'utf8'));
  const results = JSON.parse(readFileSync(join(evalDir, 'results.json'), 'utf8'));
  const { url, proc } = await serve(evalDir);
  try {
    const page = await open(url);
    const panels = await page.evaluate(() => phonemenetViewer.panels);
    assert.deepEqual(panels.map((p) => p.name), ['GT', 'zero', 'phoneme_mean', 'A']);
    assert.equal(panels[0].ground_truth, true);
    // The per-utterance LVE is results.json's for that utterance (here in mm², the table's unit).
    const own = results.methods.A.per_sequence[view.utterance].LVE;
    const shown = panels[3].metrics['LVE (mm²)'];
    assert.ok(Math.abs(shown - 100 * own) < 1e-9 * Math.max(1, shown), `LVE ${shown} vs ${own} (rig units)`);
    const labels = await page.$$eval('.label', (l) => l.map((x) => x.textContent));
    assert.ok(labels[3].includes('LVE (mm²)'), labels[3]);
    // Each panel's weights at frame k are its weights file's row k.
    const k = 9;
    const got = await page.evaluate((t) => { phonemenetViewer.seek(t); return [0, 1, 2, 3].map((i) => phonemenetViewer.weights(i)); }, k / 30);
    for (const [i, p] of view.panels.entries()) {
      const want = JSON.parse(readFileSync(join(evalDir, 'view', p.weights), 'utf8'))[k];
      const d = Math.max(...got[i].map((x, j) => Math.abs(x - want[j])));
      assert.ok(d < 1e-6, `${p.name} frame ${k}: off by ${d}`);
    }
    await page.close();
  } finally {
    proc.kill('SIGTERM');
  }
});

test('a run and a sentence: synthesised, then shown', async () => {
  const { url, proc } = await serve('--run', join(work, 'A'), '--text', 'Bob met Pam.', '--subject', 'S01', '--subject', 'S02');
  try {
    const page = await open(url);
    const panels = await page.evaluate(() => phonemenetViewer.panels);
    assert.deepEqual(panels.map((p) => [p.name, p.subject]), [['A S01', 'S01'], ['A S02', 'S02']]);
    assert.ok(panels[0].wav, 'the speech is served');
    await page.close();
  } finally {
    proc.kill('SIGTERM');
  }
});

test('bad input: one clear error each', async () => {
  const glb = readFileSync(join(exports, 'A', 'animation.glb'));
  writeFileSync(join(work, 'cut.glb'), glb.subarray(0, glb.length - 100));
  let r = cliFails('view', join(work, 'cut.glb'), '--print-session');
  assert.equal(r.code, 1);
  assert.match(r.err, /cut\.glb/);
  assert.match(r.err, /not a complete \.glb|runs past the BIN chunk|length/);
  writeFileSync(join(work, 'text.glb'), 'hello');
  r = cliFails('view', join(work, 'text.glb'), '--print-session');
  assert.match(r.err, /text\.glb/);
  r = cliFails('view', join(work, 'nowhere', 'animation.glb'), '--print-session');
  assert.match(r.err, /nowhere\/animation\.glb: not found/);
  r = cliFails('view', join(work, 'corpus'), '--print-session');
  assert.match(r.err, /no animation\.glb here or in its subfolders/);
  // A port in use: the second server says so and exits.
  const { url, proc } = await serve(exports);
  try {
    const port = new URL(url).port;
    r = cliFails('view', exports, '--port', port);
    assert.equal(r.code, 1);
    assert.match(r.err, new RegExp(`127\\.0\\.0\\.1:${port}: the port is in use`));
  } finally {
    proc.kill('SIGTERM');
  }
});
