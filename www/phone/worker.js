// The worker's half of phone captures: the one capture the worker holds open (its bytes in wasm memory),
// what the page asks of it (its summary, frame pictures for the thumbnails, the phone's rotation between
// two frames, the Stray video), and its frames as the pipeline's captures. The messages are documented in
// ../worker.js; every function here runs there, after wasm is initialised.
import { PhoneCapture } from '../pkg/refpose.js';
import { zipEntry } from './zip_entry.js';

/** Largest capture read: its bytes stay in wasm memory (4 GiB at most, shared with the pipeline). */
const MAX_BYTES = 1 << 30;
const mb = (n) => `${(n / 1e6).toFixed(1)} MB`;

/** {handle, capture, file}: handle is the id of the request that opened it. */
let held = null;

function current(handle) {
  if (!held || held.handle !== handle) throw new Error('that phone capture is no longer open: open it again');
  return held;
}

/** Opens `file` (a Record3D .r3d or a zipped Stray export), closing the capture held before. */
async function open({ file }, handle, progress) {
  if (held) { held.capture.free(); held = null; }
  if (file.size > MAX_BYTES) {
    throw new Error(`${file.name} is ${mb(file.size)}: this page reads captures of at most ${mb(MAX_BYTES)}; export a shorter capture`);
  }
  progress(`reading ${file.name} (${mb(file.size)})`);
  const bytes = new Uint8Array(await file.arrayBuffer());
  progress('reading its frame list and camera tables');
  const t0 = performance.now();
  const capture = new PhoneCapture(bytes, file.name); // copied into wasm memory once
  held = { handle, capture, file };
  return { handle, name: file.name, info: JSON.parse(capture.info()), seconds: (performance.now() - t0) / 1000 };
}

/** Frame `n`'s picture as the capture stores it, or null where its colour is only in the video. */
function frame({ handle, n }) {
  return current(handle).capture.rgbFile(n) || null;
}

/** The phone's rotation from frame `reference` to frame `query`, rows, or null without poses. */
function rotation({ handle, reference, query }) {
  const r = current(handle).capture.relativeRotation(reference, query);
  return r ? [0, 1, 2].map((i) => Array.from(r.slice(3 * i, 3 * i + 3))) : null;
}

/** A Stray export's rgb.mp4 (beside its camera_matrix.csv) as a Blob, or null when the zip has none. */
async function video({ handle }) {
  const tables = 'camera_matrix.csv';
  const pick = (names) => names.filter((n) => n.endsWith(tables))
    .map((n) => `${n.slice(0, -tables.length)}rgb.mp4`).find((n) => names.includes(n));
  return zipEntry(current(handle).file, pick, 'video/mp4');
}

const OPS = { open, frame, rotation, video };

/** Answers one request from the page, {id, op, args}, with {type: 'phone-reply', id, value | error}, once
 * wasm is `ready`. */
export async function answer({ id, op, args }, { ready, messageOf }) {
  const progress = (stage) => postMessage({ type: 'phone-progress', id, stage });
  try {
    if (!OPS[op]) throw new Error(`unknown phone request ${op}`);
    await ready;
    const value = await OPS[op](args, id, progress);
    postMessage({ type: 'phone-reply', id, value }, value instanceof Uint8Array ? [value.buffer] : []);
  } catch (err) {
    postMessage({ type: 'phone-reply', id, error: messageOf(err) });
  }
}

/** Frame `p.frame` of the open capture as a Reference or a Query with an empty mask; `p.rgb` is a picture
 * of the frame from elsewhere (the video, a still the user gave), or null for the capture's own. */
export function frameCapture(which, p) {
  const { capture } = current(p.handle);
  capture.setMinConfidence(p.minConfidence);
  return which === 'reference' ? capture.reference(p.frame, p.rgb) : capture.query(p.frame, p.rgb);
}
