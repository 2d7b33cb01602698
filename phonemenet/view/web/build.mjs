// Bundles the viewer page (src/viewer.js with three.js, GLTFLoader and OrbitControls) into OUT:
//   node build.mjs OUT NODE_MODULES
// OUT gets index.html, viewer.css, viewer.js and manifest.json (the pinned package versions and each
// file's size). Run by CMake (phonemenet/view/web/CMakeLists.txt) after `npm ci` in the build tree.
import { createRequire } from 'node:module';
import { copyFileSync, mkdirSync, readFileSync, renameSync, statSync, writeFileSync } from 'node:fs';
import { dirname, join, resolve } from 'node:path';
import { fileURLToPath } from 'node:url';

const here = dirname(fileURLToPath(import.meta.url));
const [out, modules] = process.argv.slice(2).map((p) => resolve(p));
if (!out || !modules) {
  console.error('usage: node build.mjs OUT NODE_MODULES');
  process.exit(2);
}
// esbuild from the build tree's node_modules (ESM imports do not search NODE_PATH).
const { build } = createRequire(join(modules, 'package.json'))('esbuild');
mkdirSync(out, { recursive: true });
await build({
  entryPoints: [join(here, 'src/viewer.js')],
  bundle: true,
  minify: true,
  format: 'iife',
  target: ['chrome100', 'firefox100', 'safari15'],
  nodePaths: [modules],
  outfile: join(out, 'viewer.js.partial'),
  logLevel: 'warning',
  legalComments: 'eof',
});
renameSync(join(out, 'viewer.js.partial'), join(out, 'viewer.js'));
for (const f of ['index.html', 'viewer.css']) copyFileSync(join(here, f), join(out, f));
const version = (name) => JSON.parse(readFileSync(join(modules, name, 'package.json'), 'utf8')).version;
const files = {};
for (const f of ['index.html', 'viewer.css', 'viewer.js']) files[f] = statSync(join(out, f)).size;
writeFileSync(join(out, 'manifest.json'), JSON.stringify({ three: version('three'), esbuild: version('esbuild'), files }, null, 2) + '\n');
console.log(`viewer: ${out} (three ${version('three')}, viewer.js ${files['viewer.js']} bytes)`);
