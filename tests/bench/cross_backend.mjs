// How far the tab's CPU twins (the wasm build, run here by Node's V8 as in a tab's worker) are from the
// native ones: the native CLI estimates dev pairs and writes each one's reproduction bundle, and the wasm
// build reruns every bundle and compares (the same code as the tab's "open a bundle"). Prints one line per
// pair and the largest and median differences, from which bundle.rs states its cross-backend bound.
// Needs ../shared (the LM-O pairs), www/pkg (tests/build_web.sh) and the release CLI (cargo build --release):
//   node tests/bench/cross_backend.mjs [pairs per object, default 2] [masks: gt|box, default gt]
import { execFileSync } from 'node:child_process';
import { mkdirSync, readFileSync } from 'node:fs';
import { initSync, Extractor, ReproBundle } from '../../www/pkg/refpose.js';

const root = new URL('../../', import.meta.url);
const read = (path) => readFileSync(new URL(path, root));
const LMO = new URL('../shared/data/lmo-scene2/lmo/', root).pathname;
const perObject = Number(process.argv[2] ?? 2);
const masks = process.argv[3] ?? 'gt';
initSync({ module: read('www/pkg/refpose_bg.wasm') });
const extractor = new Extractor(read('www/models/efficientnet-lite0-dense.onnx'), 0);
const { pairs } = JSON.parse(readFileSync(`${LMO}paper_pairs.json`, 'utf8'));
mkdirSync('out/cross', { recursive: true });

const rows = [];
for (const [obj, list] of Object.entries(pairs)) {
  for (const p of list.slice(0, perObject)) {
    const file = `out/cross/${obj}-${p.ref}-${p.query}.refpose.zip`;
    execFileSync('target/release/refpose', ['estimate', '--bop', LMO, '--obj', obj, '--ref', String(p.ref), '--query', String(p.query),
      '--depth-dir', 'depth_render', '--protocol', 'product', '--masks', masks, '--config', 'fast', '--device', 'cpu', '--bundle-out', file]);
    const bundle = new ReproBundle(readFileSync(file), file);
    const session = bundle.session();
    session.addSemantic(extractor);
    await session.estimate(bundle.config(), 'cpu', () => {});
    const a = JSON.parse(bundle.compare(session));
    rows.push(a);
    console.log(`${file}: ${a.rotation_deg.toFixed(4)} deg apart, loss ${(100 * a.loss_change).toFixed(4)}% (${a.reproduced ? 'within' : 'OUTSIDE'} the bound)`);
    session.free();
    bundle.free();
  }
}
const stat = (key) => {
  const v = rows.map((r) => r[key]).sort((x, y) => x - y);
  return { median: v[Math.floor(v.length / 2)], max: v[v.length - 1] };
};
const [deg, loss] = [stat('rotation_deg'), stat('loss_change')];
console.log(`${rows.length} pairs: rotation median ${deg.median.toFixed(4)} deg, max ${deg.max.toFixed(4)} deg; loss median ${(100 * loss.median).toFixed(4)}%, max ${(100 * loss.max).toFixed(4)}%; ${rows.filter((r) => !r.reproduced).length} outside the bound`);
