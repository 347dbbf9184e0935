// The pipeline off the page's thread: the page stays responsive while the masks are found, tract and the
// search run here.
// Messages in, handled one at a time in order:
//   {type: 'segment', which, id, capture}: builds one capture (its mask uploaded, or found from its box and
//     strokes) and keeps it for a run with the same id; out: {type: 'mask', ...} or {type: 'mask-error', ...};
//   {type: 'run', pair, ids, config, semantic, device}: out: progress, then result or error.
import init, { Extractor, Query, Reference, Session } from './pkg/refpose.js';

const ready = init();
let extractor = null;
/** The latest capture built for each image: {id, capture, seconds, fromBox, files} (capture is a wasm
 * object; id 0 while its mask is not the one of a request). */
const built = { reference: null, query: null };
/** The latest mask request received for each image: earlier ones still queued are skipped. */
const latest = { reference: 0, query: 0 };
const TITLE = { reference: 'The reference', query: 'The query' };

const progress = (stage, fraction) => postMessage({ type: 'progress', stage, fraction });
const messageOf = (err) => String(err && err.message ? err.message : err);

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

/** One capture from the page's files: an uploaded mask wins over a box. */
function construct(which, c) {
  const k = Float64Array.from(c.k);
  const strokes = (s) => s || undefined; // null is no strokes
  if (which === 'reference') {
    return c.mask
      ? new Reference(c.rgb, c.depth, c.unit, c.mask, k)
      : Reference.withBox(c.rgb, c.depth, c.unit, c.box, k, strokes(c.include), strokes(c.exclude));
  }
  return c.mask ? new Query(c.rgb, c.mask, k) : Query.withBox(c.rgb, c.box, k, strokes(c.include), strokes(c.exclude));
}

/** The capture for request `id`: the one built already, or built now (and kept). A new box or new strokes
 * on the same files (`c.files` names the page's loading of them) segment the decoded capture again. */
async function capture(which, c, id) {
  const b = built[which];
  if (b && id && b.id === id) return b;
  if (!c.mask && !c.box) throw new Error(`draw a box around the object on the ${which} image, or choose its mask file`);
  await ready;
  const t0 = performance.now();
  const seconds = () => (performance.now() - t0) / 1000;
  try {
    if (b && !c.mask && b.fromBox && b.files === c.files) {
      b.id = 0; // until the new mask is found
      b.capture.segment(c.box, c.include || undefined, c.exclude || undefined);
      Object.assign(b, { id, seconds: seconds() });
      return b;
    }
    const made = construct(which, c);
    if (b) b.capture.free();
    built[which] = { id, capture: made, seconds: seconds(), fromBox: !c.mask, files: c.files };
    return built[which];
  } catch (err) {
    throw new Error(`${TITLE[which]}: ${messageOf(err)}`);
  }
}

async function segment({ which, id, capture: c }) {
  if (id !== latest[which]) return; // the page has asked for a newer one since
  try {
    const b = await capture(which, c, id);
    const mask = b.capture.mask();
    postMessage({
      type: 'mask', which, id, width: b.capture.width, height: b.capture.height, mask,
      box: b.capture.segmentedBox, seconds: b.seconds,
    }, [mask.buffer]);
  } catch (err) {
    postMessage({ type: 'mask-error', which, id, message: messageOf(err) });
  }
}

const picture = (session, which, size) => ({ width: size[0], height: size[1], rgba: session.picture(which) });

async function run({ pair, ids, config, semantic, device }) {
  await ready;
  const times = {};
  const boxes = ['reference', 'query'].filter((w) => !pair[w].mask).length;
  progress(boxes ? `finding the mask${boxes > 1 ? 's' : ''} from the box${boxes > 1 ? 'es' : ''}` : 'decoding the captures', 0.02);
  const reference = await capture('reference', pair.reference, ids.reference);
  const query = await capture('query', pair.query, ids.query);
  // Decoding and checking the files, and finding the masks from the boxes (when the page asked for them
  // before, this is the time it took then).
  times[boxes ? 'masks' : 'decode'] = reference.seconds + query.seconds;
  progress('cropping and building the 2.5D mesh', 0.06);
  const session = await timed(times, 'mesh', () => new Session(reference.capture, query.capture));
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

async function handle(m) {
  if (m.type === 'segment') {
    await segment(m);
  } else if (m.type === 'run') {
    try {
      const out = await run(m);
      postMessage({ type: 'result', ...out });
    } catch (err) {
      postMessage({ type: 'error', message: messageOf(err) });
    }
  }
}

let queue = Promise.resolve();
onmessage = (e) => {
  if (e.data.type === 'segment') latest[e.data.which] = e.data.id;
  queue = queue.then(() => handle(e.data));
};
