// Milliseconds per image of the feature extractor in the browser build (wasm32 + simd128), run by
// Node's V8 (the engine of Chromium), one thread as in a tab. Build www/pkg first (npm test does):
//   node tests/bench/wasm_features.mjs [sizes, default 224,448] [repetitions, default 7] [model .onnx]
// It times Extractor.extract (resize to the working size, the tract run, the feature grid) on the
// sample's reference image; the median of the repetitions after one warm-up run.
import { readFileSync } from 'node:fs';
import { performance } from 'node:perf_hooks';
import { initSync, Picture, Extractor } from '../../www/pkg/refpose.js';

const root = new URL('../../', import.meta.url);
const read = (path) => readFileSync(new URL(path, root));
initSync({ module: read('www/pkg/refpose_bg.wasm') });

const sizes = (process.argv[2] ?? '224,448').split(',').map(Number);
const reps = Number(process.argv[3] ?? 7);
const model = process.argv[4] ? readFileSync(process.argv[4]) : read('www/models/efficientnet-lite0-dense.onnx');
const picture = new Picture(read('www/sample/test/000002/rgb/001107.png'));

const median = (xs) => {
  const s = [...xs].sort((a, b) => a - b);
  return s.length % 2 ? s[(s.length - 1) / 2] : (s[s.length / 2 - 1] + s[s.length / 2]) / 2;
};

console.log(`node ${process.version}; picture ${picture.width}x${picture.height}; median of ${reps} after one warm-up`);
console.log('size  grid         extract ms');
for (const size of sizes) {
  const extractor = new Extractor(model, size);
  let grid = extractor.extract(picture);
  const times = [];
  for (let i = 0; i < reps; i++) {
    const t0 = performance.now();
    grid = extractor.extract(picture);
    times.push(performance.now() - t0);
  }
  console.log(`${String(size).padEnd(5)} ${grid.padEnd(12)} ${median(times).toFixed(1)}`);
}
