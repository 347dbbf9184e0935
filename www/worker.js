// The pipeline off the page's thread: the page stays responsive while the masks are found, tract and the
// search run here.
// Messages in, handled one at a time in order:
//   {type: 'segment', which, id, capture}: builds one capture (its mask uploaded, or found from its box and
//     strokes) and keeps it for a run with the same id; out: {type: 'mask', ..., kHow} or
//     {type: 'mask-error', ...} (kHow: how an approximate K was found, or undefined);
//   {type: 'run', pair, ids, config, semantic, device, workers, live, restart, link, expect, fault}: out: progress,
//     then result ({summary, pictures, mesh, workers, times, kHow, tracker, restart, link, reproduction}) or
//     error; the CPU twins' search runs on `workers` (this one and helpers, pool/pool.js); with `live`, a
//     tracker starts at the estimate (tracker: true), or with `restart` too the tracker held takes the
//     estimate up (a lost track's full search; `restart` is then its step, as a 'tracked' step); with
//     `link` (a link state's inputs, the sample's), `link` is
//     the hash that reruns it; with `expect` (a link's result), `reproduction` is {agreement, expected};
//     `fault: 'gpu-lost'` destroys the GPU device before a run on it, `fault: 'gpu-oom'` gives it only 8 MiB
//     for render targets (the faults a test injects);
//   {type: 'reproduce', bytes, name, device, workers, expect}: reruns a reproduction bundle; out as for a run, with
//     `reproduction` {agreement, expected (the bundle's record), rerun, bundle, refpose, modelNote, frames}; a link's
//     `expect` must be the bundle's record;
//   {type: 'ask', id, op, args}: out {type: 'answer', id, value} or {type: 'answer', id, error}; ops:
//     bundle -> the last run's reproduction bundle (bytes, transferred); bundle-link {url, device} -> the
//     hash of a link to that bundle published at url; files-link {inputs, device} -> the hash of a link
//     to the last run's files at the addresses `inputs` states; read-link {hash, origin} -> {state,
//     fetches: [{what, url, bytes, host}] (the files the link would download)}; draw
//     {pose} -> the mesh at a mesh pose over the whole query ({width, height, rgba, axes}); orbit {yaw, pitch,
//     size, pose} -> the mesh from an orbiting camera ({size, rgba, marks: the query camera's u, v, depth, the
//     centre's u, v});
//   {type: 'track', rgba, width, height, k}: one frame for the tracker made by the last run whose `live` was
//     set (from its estimate); out: {type: 'tracked', step, overlay: {width, height, rgba}} (the mesh at the
//     new pose at half the frame's size) or {type: 'tracked', error};
//   {type: 'model'}: starts downloading the feature model (after the wasm), for a run with semantic maps;
//     answered by downloads only; queued like the others, so that the masks asked for before it are found
//     first, but a run after it does not wait for the download to start it.
// Downloads (the wasm when the worker starts, the model when asked for or first needed) report as
//   {type: 'download', what: 'wasm' | 'model', loaded, total, done, seconds} (bytes; total 0 where the
//   server does not say), then {type: 'ready', seconds} once the wasm runs, or {type: 'load-error', what,
//   message}. Both files are asked for with their build's version (pkg/version.js), which the service
//   worker (sw.js) keeps them under.
//   {type: 'phone', id, op, args}: a request about the phone capture the worker holds (phone/worker.js);
//     out: {type: 'phone-progress', id, stage} while it works, then {type: 'phone-reply', id, value} or
//     {type: 'phone-reply', id, error}. The ops and their values:
//       open {file} -> {handle, name, info, seconds}: reads the File and opens it (the capture held before
//         is closed); `handle` names it in the requests after;
//       frame {handle, n} -> the bytes of frame n's picture (transferred), or null where its colour is only
//         in the video;
//       rotation {handle, reference, query} -> the phone's rotation between two frames (rows) or null;
//       video {handle} -> a Stray export's rgb.mp4 as a Blob, or null.
// A capture is one of the page's uploads ({rgb, depth?, unit?, mask, k, box, include, exclude, files}; a
// query's k may be null: its EXIF gives an approximate one) or a frame of the phone capture ({phone:
// {handle, frame, rgb, minConfidence}, mask, box, include, exclude, files}).
import './pkg/version.js'; // self.REFPOSE_VERSION: {build, model}, written by tests/build_web.sh
import init, { Extractor, Query, ReproBundle, Reference, Session, approximateK, makeLink, readLink } from './pkg/refpose.js';
import { answer, frameCapture } from './phone/worker.js';
import { Pool } from './pool/pool.js';

const VERSION = self.REFPOSE_VERSION;
const WASM_URL = `pkg/refpose_bg.wasm?v=${VERSION.build}`;
const MODEL_FILE = 'efficientnet-lite0-dense.onnx';
const MODEL_URL = `models/${MODEL_FILE}?v=${VERSION.model}`;
/** The most workers a search runs on (this one and its helpers). */
const MAX_WORKERS = 8;
/** Least milliseconds between two download reports (the first and the last are always sent). */
const REPORT_MS = 50;

const messageOf = (err) => String(err && err.message ? err.message : err);

/** Fetches `url` as a Response whose body reports its bytes as they arrive ({type: 'download'}), so that
 * the page can show them; the wasm is compiled from it as it streams in. */
async function download(what, url) {
  const t0 = performance.now();
  let res;
  try {
    res = await fetch(url);
  } catch (err) {
    throw new Error(`cannot fetch ${url.split('?')[0]} (${messageOf(err)}): this browser has no copy of it yet; connect to the network once`);
  }
  if (!res.ok) throw new Error(`cannot fetch ${url.split('?')[0]} (HTTP ${res.status})`);
  // A compressed response's length is not the length of its bytes as read here.
  const total = res.headers.get('content-encoding') ? 0 : Number(res.headers.get('content-length')) || 0;
  let loaded = 0;
  let last = -Infinity;
  const report = (done) => {
    last = performance.now();
    postMessage({ type: 'download', what, loaded, total, done, seconds: (last - t0) / 1000 });
  };
  report(false);
  const body = res.body.pipeThrough(new TransformStream({
    transform(chunk, out) {
      loaded += chunk.byteLength;
      if (performance.now() - last >= REPORT_MS) report(false);
      out.enqueue(chunk);
    },
    flush() { report(true); },
  }));
  return new Response(body, { status: res.status, headers: res.headers });
}

/** The wasm compiled as it streams in (a server that does not call it application/wasm gets it read
 * whole first): this worker's instance and its helpers' are made from it. */
async function compile() {
  const res = await download('wasm', WASM_URL);
  if (res.headers.get('content-type')?.startsWith('application/wasm')) return WebAssembly.compileStreaming(res);
  return WebAssembly.compile(await res.arrayBuffer());
}

const t0 = performance.now();
const wasmModule = compile();
const ready = wasmModule.then((module) => init({ module_or_path: module }));
ready.then(
  () => postMessage({ type: 'ready', seconds: (performance.now() - t0) / 1000 }),
  (err) => postMessage({ type: 'load-error', what: 'wasm', message: messageOf(err) }),
);
/** The helper workers that score shares of the search with this one (pool/pool.js). */
let pool = null;
/** The pool with `workers` - 1 helpers (the page's choice; at most MAX_WORKERS in all). */
async function poolOf(workers) {
  const module = await wasmModule;
  pool ||= new Pool(module);
  pool.resize(Math.max(0, Math.min(Math.floor(workers) || 1, MAX_WORKERS) - 1));
  return pool;
}
let extractor = null;
/** The live mode's tracker, made from the last run whose query was a frozen frame. */
let tracker = null;
let extractorLoad = null;
/** The feature model's bytes, downloaded once (after the wasm, so that the two do not share the line). */
let modelBytes = null;
/** The latest capture built for each image: {id, capture, kHow, seconds, fromBox, files, priorFrom} (capture
 * is a wasm object; id 0 while its mask is not the one of a request; kHow says how an approximate K was
 * found; priorFrom, the reference's request whose mask gave a query its semantic prior, 0 for none). */
const built = { reference: null, query: null };
/** The latest mask request received for each image: earlier ones still queued are skipped. */
const latest = { reference: 0, query: 0 };
const TITLE = { reference: 'The reference', query: 'The query' };

const progress = (stage, fraction) => postMessage({ type: 'progress', stage, fraction });

/** What each search stage does, and the share of the bar it fills (a search without a coarse stage
 * gives its full stage the coarse stage's share too). */
const STAGES = {
  coarse: { what: 'coarse stage at reduced size', span: [0.3, 0.62] },
  full: { what: 'full size', span: [0.62, 0.74] },
  depth: { what: 'the distance of the best', span: [0.74, 0.77] },
  local: { what: 'around the best', span: [0.77, 0.85] },
};
const REFINE_SPAN = [0.85, 0.97];
/** Least milliseconds between two progress messages inside a stage. */
const PROGRESS_MS = 100;

/** A receiver of the estimate's reports (JSON of a Progress) that tells the page how far it has got. */
function stageProgress(device) {
  let coarse = false;
  let last = -Infinity;
  return (json) => {
    const p = JSON.parse(json);
    const finished = p.kind === 'scored' ? p.done === p.total : p.step === p.steps;
    if (!finished && performance.now() - last < PROGRESS_MS) return;
    last = performance.now();
    if (p.kind === 'refined') {
      const [a, b] = REFINE_SPAN;
      const which = p.starts > 1 ? `hypothesis ${p.start} of the best ${p.starts}` : 'the best';
      const done = (p.start - 1 + p.step / p.steps) / p.starts;
      progress(`refining ${which} by gradient steps: ${p.step} of at most ${p.steps}, loss ${p.loss.toFixed(4)}`, a + (b - a) * done);
      return;
    }
    coarse ||= p.stage === 'coarse';
    const stage = STAGES[p.stage];
    const [a, b] = p.stage === 'full' && !coarse ? [STAGES.coarse.span[0], stage.span[1]] : stage.span;
    progress(`searching rotations on ${device}, ${stage.what}: ${p.done} of ${p.total} scored`, a + ((b - a) * p.done) / p.total);
  };
}

/** Runs `f` and records its seconds under `name` in `times`. */
async function timed(times, name, f) {
  const t0 = performance.now();
  const out = await f();
  times[name] = (performance.now() - t0) / 1000;
  return out;
}

/** Starts the feature model's download unless it has started (a failed one starts again). */
function fetchModel() {
  if (!modelBytes) {
    modelBytes = ready
      .then(() => download('model', MODEL_URL))
      .then(async (res) => new Uint8Array(await res.arrayBuffer()));
    modelBytes.catch((err) => {
      modelBytes = null;
      postMessage({ type: 'load-error', what: 'model', message: messageOf(err) });
    });
  }
  return modelBytes;
}

/** The feature extractor, built once its model is here (one build, however many ask at once). */
function loadExtractor() {
  if (!extractorLoad) {
    extractorLoad = fetchModel().then(
      (bytes) => {
        extractor = new Extractor(bytes, 0);
        modelBytes = null; // its bytes are in the extractor now
        return extractor;
      },
      (err) => {
        throw new Error(`the feature model: ${messageOf(err)} (or turn the semantic maps off)`);
      },
    );
    extractorLoad.catch(() => { extractorLoad = null; });
  }
  return extractorLoad;
}

const strokes = (s) => s || undefined; // null is no strokes

/** K of an upload: the one given, or for a query without one, the approximate K of its EXIF. */
function kOf(which, c) {
  if (c.k) return { k: Float64Array.from(c.k), kHow: undefined };
  const found = which === 'query' ? approximateK(c.rgb) : undefined;
  if (!found) {
    throw new Error(`give the ${which} K (fx, fy, cx, cy in pixels)${which === 'query' ? ': its picture has no EXIF focal length to approximate it from' : ''}`);
  }
  const { k, how } = JSON.parse(found);
  return { k: Float64Array.from(k), kHow: how };
}

/** A frame of the phone capture with its mask: an uploaded mask wins over a box. */
function phoneFrame(which, c) {
  const capture = frameCapture(which, c.phone);
  try {
    if (c.mask) capture.setMask(c.mask);
    else capture.segment(c.box, strokes(c.include), strokes(c.exclude));
  } catch (err) {
    capture.free();
    throw err;
  }
  return { capture, kHow: undefined };
}

/** One capture from the page's files or the phone capture's frames: an uploaded mask wins over a box. */
function construct(which, c) {
  if (c.phone) return phoneFrame(which, c);
  const { k, kHow } = kOf(which, c);
  const [inc, exc] = [strokes(c.include), strokes(c.exclude)];
  let capture;
  if (which === 'reference') {
    capture = c.mask
      ? new Reference(c.rgb, c.depth, c.unit, c.mask, k)
      : Reference.withBox(c.rgb, c.depth, c.unit, c.box, k, inc, exc);
  } else {
    capture = c.mask ? new Query(c.rgb, c.mask, k) : Query.withBox(c.rgb, c.box, k, inc, exc);
  }
  return { capture, kHow };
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
      Object.assign(b, { id, seconds: seconds(), priorFrom: 0 });
      return b;
    }
    const { capture: made, kHow } = construct(which, c);
    if (b) b.capture.free();
    built[which] = { id, capture: made, kHow, seconds: seconds(), fromBox: !c.mask, files: c.files, priorFrom: 0 };
    return built[which];
  } catch (err) {
    throw new Error(`${TITLE[which]}: ${messageOf(err)}`);
  }
}

/** Shows the page the mask capture `b` now has. */
function postMask(which, id, b) {
  const mask = b.capture.mask();
  postMessage({
    type: 'mask', which, id, width: b.capture.width, height: b.capture.height, mask,
    box: b.capture.segmentedBox, seconds: b.seconds, kHow: b.kHow, withPrior: Boolean(b.priorFrom),
  }, [mask.buffer]);
}

/** Whether the query, found from its box, is still to be cut with the prior of the reference as it is now. */
const wantsPrior = (query, reference) => query.fromBox && reference.id && query.priorFrom !== reference.id;

/** With semantic maps on, a query found from its box is cut again helped by what the reference's object
 * looks like to the feature model (BENCHMARKS.md, "A semantic prior for the query's mask"), and remembers
 * which of the reference's masks the prior came from. */
function addPrior(query, reference, c, ex) {
  const t0 = performance.now();
  if (query.capture.segmentWithPrior(c.box, c.include || undefined, c.exclude || undefined, ex, reference.capture)) {
    Object.assign(query, { seconds: query.seconds + (performance.now() - t0) / 1000, priorFrom: reference.id });
  }
}

async function segment({ which, id, capture: c, semantic }) {
  if (id !== latest[which]) return; // the page has asked for a newer one since
  try {
    const b = await capture(which, c, id);
    // While the box is drawn, the prior only once the model is here (the run loads it otherwise).
    const reference = built.reference;
    if (which === 'query' && semantic && extractor && reference && wantsPrior(b, reference)) {
      addPrior(b, reference, c, extractor);
    }
    postMask(which, id, b);
  } catch (err) {
    postMessage({ type: 'mask-error', which, id, message: messageOf(err) });
  }
}

const picture = (session, which, size) => ({ width: size[0], height: size[1], rgba: session.picture(which) });

/** The last estimate's session: its bundle and its result, until the next run. */
let lastSession = null;
/** That session's reproduction bundle, once asked for (it is written once however often asked). */
let lastBundle = null;
function keepSession(session) {
  if (lastSession) lastSession.free();
  lastSession = session;
  lastBundle = null;
}

/** The last estimate's session, or why there is none. */
function estimated() {
  if (!lastSession) throw new Error('no estimate yet: run one first');
  return lastSession;
}

/** The last estimate's reproduction bundle. */
function bundleOfLast() {
  lastBundle ||= estimated().bundle(MODEL_FILE);
  return lastBundle;
}

/** Searches and refines a prepared session (the semantic maps added with `ex` when given) and draws it. */
async function solve(session, { config, device, ex, times, workers, fault }) {
  const mesh = session.meshSize();
  if (ex) {
    progress('semantic maps of both crops (tract, on the CPU)', 0.15);
    await timed(times, 'features', () => session.addSemantic(ex));
  }
  const where = { gpu: 'WebGPU', cpu: 'the CPU', auto: 'the fastest device' }[device];
  progress(`searching rotations on ${where}`, 0.3);
  const report = stageProgress(where);
  const helpers = await poolOf(workers);
  const asked = device === 'gpu' && ['gpu-lost', 'gpu-oom'].includes(fault) ? fault : device;
  const summary = JSON.parse(await timed(times, 'estimate', () => session.estimate(config, asked, report, helpers)));
  progress('drawing', 0.97);
  const loss = session.lossSize();
  const refSize = session.referenceSize();
  const pose = summary.mesh_pose;
  const pictures = {
    reference: picture(session, 'reference', refSize),
    query: picture(session, 'query', loss),
    render: { width: loss[0], height: loss[1], rgba: session.render(Float64Array.from(pose.rows.flat()), Float64Array.from(pose.translation)) },
  };
  if (ex) {
    pictures.refSem = picture(session, 'reference-semantic', refSize);
    pictures.qSem = picture(session, 'query-semantic', loss);
  }
  // The drawn result: the whole query with the estimate over it, and every hypothesis's render.
  const [width, height] = session.querySize();
  pictures.full = { width, height, rgba: session.queryPicture() };
  pictures.drawn = drawn(session, pose);
  pictures.hypotheses = summary.top_k.map((h) => ({
    width: loss[0], height: loss[1], rgba: session.render(Float64Array.from(h.mesh_pose.rows.flat()), Float64Array.from(h.mesh_pose.translation)),
  }));
  return { summary, pictures, mesh, workers: helpers.count + 1 };
}

/** The mesh at a mesh pose over the whole query picture, and the object's axes there. */
function drawn(session, pose) {
  const [r, t] = [Float64Array.from(pose.rows.flat()), Float64Array.from(pose.translation)];
  const [width, height] = session.querySize();
  return { width, height, rgba: session.queryOverlay(r, t), axes: Array.from(session.queryAxes(r, t)) };
}

/** The link state of a run ({device, inputs, expect}) as the hash that reruns it. */
const linkOf = (device, inputs, session) => makeLink(JSON.stringify({ device, inputs, expect: JSON.parse(session.expected()) }));

async function run({ pair, ids, config, semantic, device, workers, live, restart, link, expect, fault }) {
  await ready;
  poolOf(workers); // the helpers start while the masks, the model and the mesh are made
  const times = {};
  const boxes = ['reference', 'query'].filter((w) => !pair[w].mask).length;
  progress(boxes ? `finding the mask${boxes > 1 ? 's' : ''} from the box${boxes > 1 ? 'es' : ''}` : 'decoding the captures', 0.02);
  const reference = await capture('reference', pair.reference, ids.reference);
  const query = await capture('query', pair.query, ids.query);
  // Decoding and checking the files, and finding the masks from the boxes (when the page asked for them
  // before, this is the time it took then).
  times[boxes ? 'masks' : 'decode'] = reference.seconds + query.seconds;
  let ex = null;
  if (semantic) {
    progress('loading the feature model', 0.06);
    ex = await timed(times, 'model', loadExtractor);
    if (wantsPrior(query, reference)) {
      progress('the query\'s mask again, helped by the reference\'s semantic features', 0.08);
      await timed(times, 'prior', () => addPrior(query, reference, pair.query, ex));
      postMask('query', ids.query, query);
    }
  }
  progress('cropping and building the 2.5D mesh', 0.1);
  const session = await timed(times, 'mesh', () => new Session(reference.capture, query.capture));
  keepSession(session);
  const out = await solve(session, { config, device, ex, times, workers, fault });
  const pose = out.summary.mesh_pose;
  const [r, t] = [Float64Array.from(pose.rows.flat()), Float64Array.from(pose.translation)];
  let restarted = null;
  if (live && restart && tracker) {
    restarted = JSON.parse(tracker.restart(session, r, t));
  } else {
    if (tracker) tracker.free();
    tracker = live ? session.tracker(config, r, t) : null;
  }
  return {
    ...out, times, kHow: query.kHow, tracker: Boolean(tracker), restart: restarted,
    link: link ? linkOf(device, link, session) : null,
    reproduction: expect ? { agreement: JSON.parse(session.compare(JSON.stringify(expect))), expected: expect, rerun: JSON.parse(session.expected()) } : null,
  };
}

/** Reruns a reproduction bundle's bytes (`expect`: the result a link says it holds, or null) and compares
 * the new result with the recorded one. */
async function reproduce({ bytes, name, device, workers, expect }) {
  await ready;
  const times = {};
  progress('reading the bundle', 0.02);
  const bundle = await timed(times, 'bundle', () => new ReproBundle(bytes, name));
  try {
    const manifest = JSON.parse(bundle.manifest());
    const recorded = JSON.parse(bundle.expected());
    if (expect && !bundle.records(JSON.stringify(expect))) {
      throw new Error(`${name} records another result than the link that named it (loss ${recorded.loss} on ${recorded.backend}, the link: ${expect.loss} on ${expect.backend}): the file at that address was changed since the link was made`);
    }
    let ex = null;
    if (manifest.model) {
      progress('loading the feature model', 0.06);
      ex = await timed(times, 'model', loadExtractor);
    }
    progress('cropping and building the 2.5D mesh', 0.1);
    const session = await timed(times, 'mesh', () => bundle.session());
    keepSession(session);
    const out = await solve(session, { config: bundle.config(), device, ex, times, workers });
    return {
      ...out, times, kHow: null, tracker: false, link: null,
      reproduction: {
        agreement: JSON.parse(bundle.compare(session)), expected: recorded, rerun: JSON.parse(session.expected()),
        bundle: name, refpose: manifest.refpose,
        modelNote: manifest.model && manifest.model !== MODEL_FILE ? `the bundle was made with the model ${manifest.model}; this tab has ${MODEL_FILE}` : null,
        frames: { reference: manifest.reference.provenance, query: manifest.query.provenance },
      },
    };
  } finally {
    bundle.free();
  }
}

/** The page's questions about reproduction: a bundle of the last run, a link to one, a link read. */
function ask({ op, args }) {
  // A copy, as the answer's bytes are transferred to the page.
  if (op === 'bundle') return bundleOfLast().slice();
  if (op === 'bundle-link') {
    return linkOf(args.device, { kind: 'bundle', url: args.url, bytes: bundleOfLast().length }, estimated());
  }
  if (op === 'files-link') return linkOf(args.device, args.inputs, estimated());
  if (op === 'read-link') return JSON.parse(readLink(args.hash, args.origin));
  if (op === 'draw') return drawn(estimated(), args.pose);
  if (op === 'orbit') {
    const [r, t] = [Float64Array.from(args.pose.rows.flat()), Float64Array.from(args.pose.translation)];
    const view = estimated().orbit(args.yaw, args.pitch, args.size, r, t);
    try {
      return { size: args.size, rgba: view.rgba(), marks: Array.from(view.marks()) };
    } finally {
      view.free();
    }
  }
  throw new Error(`unknown question ${op}`);
}

/** One frame tracked, and the mesh drawn at its pose at half the frame's size. */
function track({ rgba, width, height, k }) {
  if (!tracker) throw new Error('there is no estimate to track from: freeze a frame and estimate it first');
  const step = JSON.parse(tracker.step(rgba, width, height, Float64Array.from(k)));
  const [w, h] = [Math.floor(width / 2), Math.floor(height / 2)];
  const half = [k[0] / 2, k[1] / 2, (k[2] + 0.5) / 2 - 0.5, (k[3] + 0.5) / 2 - 0.5];
  return { step, overlay: { width: w, height: h, rgba: tracker.overlay(w, h, Float64Array.from(half)) } };
}

async function handle(m) {
  if (m.type === 'segment') {
    await segment(m);
  } else if (m.type === 'track') {
    try {
      const out = track(m);
      postMessage({ type: 'tracked', ...out }, [out.overlay.rgba.buffer]);
    } catch (err) {
      postMessage({ type: 'tracked', error: messageOf(err) });
    }
  } else if (m.type === 'phone') {
    await answer(m, { ready, messageOf });
  } else if (m.type === 'run' || m.type === 'reproduce') {
    try {
      const out = await (m.type === 'run' ? run(m) : reproduce(m));
      postMessage({ type: 'result', ...out });
    } catch (err) {
      postMessage({ type: 'error', message: messageOf(err) });
    }
  } else if (m.type === 'ask') {
    await ready;
    try {
      const value = ask(m);
      postMessage({ type: 'answer', id: m.id, value }, value instanceof Uint8Array ? [value.buffer] : []);
    } catch (err) {
      postMessage({ type: 'answer', id: m.id, error: messageOf(err) });
    }
  }
}

let queue = Promise.resolve();
onmessage = (e) => {
  if (e.data.type === 'model') {
    // Built as soon as the model is here, so that a query box is cut with the semantic prior while it is
    // drawn; a failed download is reported by fetchModel.
    queue = queue.then(() => { if (!extractor) loadExtractor().catch(() => {}); });
    return;
  }
  if (e.data.type === 'segment') latest[e.data.which] = e.data.id;
  queue = queue.then(() => handle(e.data));
};
