// The pipeline off the page's thread: the page stays responsive while tract and the search run here.
// Messages in: {type: 'run', pair, config, semantic, device}. Out: progress, result or error.
import init, { Extractor, Query, Reference, Session } from './pkg/refpose.js';

const ready = init();
let extractor = null;

const progress = (stage, fraction) => postMessage({ type: 'progress', stage, fraction });

/** Runs `f` and records its seconds under `name` in `times`. */
async function timed(times, name, f) {
  const t0 = performance.now();
  const out = await f();
  times[name] = (performance.now() - t0) / 1000;
  return out;
}

async function loadExtractor() {
  if (!extractor) {
    const res = await fetch('models/efficientnet-lite0-dense.onnx');
    if (!res.ok) throw new Error(`cannot fetch the feature model (HTTP ${res.status})`);
    extractor = new Extractor(new Uint8Array(await res.arrayBuffer()), 0);
  }
  return extractor;
}

const picture = (session, which, size) => ({ width: size[0], height: size[1], rgba: session.picture(which) });

async function run({ pair, config, semantic, device }) {
  await ready;
  const times = {};
  progress('decoding the captures', 0.02);
  const r = pair.reference;
  const [reference, query] = await timed(times, 'decode', () => [
    new Reference(r.rgb, r.depth, r.unit, r.mask, Float64Array.from(r.k)),
    new Query(pair.query.rgb, pair.query.mask, Float64Array.from(pair.query.k)),
  ]);
  progress('cropping and building the 2.5D mesh', 0.06);
  const session = await timed(times, 'mesh', () => new Session(reference, query));
  const mesh = session.meshSize();
  if (semantic) {
    progress('loading the feature model', 0.1);
    const ex = await timed(times, 'model', loadExtractor);
    progress('semantic maps of both crops (tract, on the CPU)', 0.15);
    await timed(times, 'features', () => session.addSemantic(ex));
  }
  const where = { gpu: 'WebGPU', cpu: 'the CPU', auto: 'the fastest device' }[device];
  progress(`searching rotations and refining the best on ${where}`, 0.3);
  const summary = JSON.parse(await timed(times, 'estimate', () => session.estimate(config, device)));
  progress('drawing', 0.97);
  const loss = session.lossSize();
  const refSize = session.referenceSize();
  const pose = summary.mesh_pose;
  const pictures = {
    reference: picture(session, 'reference', refSize),
    query: picture(session, 'query', loss),
    render: { width: loss[0], height: loss[1], rgba: session.render(Float64Array.from(pose.rows.flat()), Float64Array.from(pose.translation)) },
  };
  if (semantic) {
    pictures.refSem = picture(session, 'reference-semantic', refSize);
    pictures.qSem = picture(session, 'query-semantic', loss);
  }
  session.free();
  return { summary, pictures, mesh, times };
}

onmessage = async (e) => {
  if (e.data.type !== 'run') return;
  try {
    const out = await run(e.data);
    postMessage({ type: 'result', ...out });
  } catch (err) {
    postMessage({ type: 'error', message: String(err && err.message ? err.message : err) });
  }
};
