// The page's half of phone captures (a Record3D .r3d or a zipped Stray Scanner export): the capture's File
// goes to the worker, which opens it; the page shows its summary and a strip of its frames (thumbnails
// fetched from the worker only when they scroll into view), lets the user pick the reference and the query
// frame (or a query picture from elsewhere), shows the phone's own rotation between them, and hands the
// pair to the page's editors like any other pair. Stray colour that is only in rgb.mp4 is taken from the
// video by the browser, or from a still picture the user gives where the browser cannot decode it.
import { videoFrame } from './video_frame.js';
import { decodable } from '../picture.js';

const $ = (id) => document.getElementById(id);
/** Most thumbnails in the strip, evenly spaced over the capture (any frame can still be typed in). */
const MAX_THUMBS = 36;
const ROLE = { reference: 'ref', query: 'q' };

const phone = {
  worker: null,
  requests: new Map(), // id -> {resolve, reject, progress}
  nextId: 0,
  opened: null, // {handle, name, info}
  frames: new Map(), // frame number -> Promise of its picture (a Blob) or null
  urls: [], // thumbnails' object URLs, revoked when another capture opens
  observer: null,
  video: null, // Promise of the Stray video (a Blob) or null
};

/** One request to the worker (ops in ../worker.js); `progress` gets its stages. */
function ask(op, args, progress = () => {}) {
  const id = ++phone.nextId;
  return new Promise((resolve, reject) => {
    phone.requests.set(id, { resolve, reject, progress });
    phone.worker.postMessage({ type: 'phone', id, op, args });
  });
}

/** The worker's phone-progress and phone-reply messages (app.js routes them here). */
export function onPhoneMessage(m) {
  const r = phone.requests.get(m.id);
  if (!r) return;
  if (m.type === 'phone-progress') {
    r.progress(m.stage);
    return;
  }
  phone.requests.delete(m.id);
  if (m.error !== undefined) r.reject(new Error(m.error));
  else r.resolve(m.value);
}

function status(text, kind = 'note') {
  $('phone-status').textContent = text;
  $('phone-status').className = kind;
  $('phone-status').dataset.state = kind;
}

/** Frame n's picture as the capture stores it (a Blob), or null where its colour is only in the video. */
function framePicture(n) {
  if (!phone.frames.has(n)) {
    const { handle } = phone.opened;
    phone.frames.set(n, ask('frame', { handle, n }).then((bytes) => (bytes ? new Blob([bytes]) : null)));
  }
  return phone.frames.get(n);
}

// ---- Opening and the summary ---------------------------------------------------------------------------

async function open(file) {
  phone.opened = null;
  phone.frames.clear();
  phone.video = null;
  for (const u of phone.urls) URL.revokeObjectURL(u);
  phone.urls = [];
  $('phone-loaded').hidden = true;
  $('load-phone').disabled = true;
  // Files chosen for the frames of another capture do not belong to this one.
  for (const id of ['phone-ref-still', 'phone-q-still', 'phone-ref-mask', 'phone-q-mask', 'phone-q-rgb']) $(id).value = '';
  $('phone-stills').hidden = true;
  const t0 = performance.now();
  let stage = 'sending it to the worker';
  const tick = () => status(`Opening ${file.name}: ${stage}… ${((performance.now() - t0) / 1000).toFixed(0)} s`, 'busy');
  tick();
  const timer = setInterval(tick, 500);
  try {
    phone.opened = await ask('open', { file }, (s) => { stage = s; tick(); });
  } catch (err) {
    status(err.message, 'error');
    return;
  } finally {
    clearInterval(timer);
  }
  const { info, name, seconds } = phone.opened;
  const [first, last] = [info.frames[0], info.frames[info.frames.length - 1]];
  $('phone-ref').value = first;
  $('phone-q').value = last;
  for (const id of ['phone-ref', 'phone-q']) { $(id).min = first; $(id).max = last; }
  document.querySelector('input[name="phone-role"][value="reference"]').checked = true;
  showSummary(name, info);
  buildStrip(info.frames);
  status(`Opened ${name} in ${((performance.now() - t0) / 1000).toFixed(2)} s (its tables in ${seconds.toFixed(2)} s). ` +
    'Pick the reference frame and the query frame.', 'ok');
  $('phone-loaded').hidden = false;
  await showRotation();
}

function showSummary(name, info) {
  const size = (s) => (s ? `${s[0]}x${s[1]}` : 'not stated (found from each frame)');
  const app = { record3d: 'Record3D', stray: 'Stray Scanner' }[info.app] || info.app;
  const [first, last] = [info.frames[0], info.frames[info.frames.length - 1]];
  $('phone-summary').textContent = `${name}: a ${app} capture, ${info.frames.length} frames with depth (${first}–${last}), ` +
    `RGB ${size(info.rgb_size)}, depth ${size(info.depth_size)}, K fx ${info.k[0].toFixed(1)} fy ${info.k[1].toFixed(1)} ` +
    `cx ${info.k[2].toFixed(1)} cy ${info.k[3].toFixed(1)}, ${info.poses} camera poses` +
    (info.rgb_in_capture ? '.' : '; its colour is in rgb.mp4 (taken from the video when a frame is used).');
}

// ---- The strip of thumbnails ---------------------------------------------------------------------------

/** At most `k` of `frames`, evenly spaced, the first and the last included. */
function evenly(frames, k) {
  if (frames.length <= k) return frames;
  return Array.from({ length: k }, (_, i) => frames[Math.round((i * (frames.length - 1)) / (k - 1))]);
}

function buildStrip(frames) {
  const strip = $('phone-strip');
  if (phone.observer) phone.observer.disconnect();
  strip.replaceChildren();
  // Only the thumbnails in view (and a screen's width ahead) ask the worker for their picture.
  phone.observer = new IntersectionObserver((entries) => {
    for (const e of entries.filter((x) => x.isIntersecting)) {
      phone.observer.unobserve(e.target);
      loadThumb(e.target);
    }
  }, { root: strip, rootMargin: '0px 100% 0px 100%' });
  for (const n of evenly(frames, MAX_THUMBS)) {
    const b = document.createElement('button');
    b.type = 'button';
    b.className = 'thumb';
    b.dataset.n = String(n);
    b.title = `frame ${n}`;
    const img = document.createElement('img');
    img.alt = `frame ${n}`;
    const label = document.createElement('span');
    label.textContent = String(n);
    b.append(img, label);
    b.onclick = () => pick(n);
    strip.append(b);
    phone.observer.observe(b);
  }
  markPicked();
}

async function loadThumb(el) {
  const handle = phone.opened.handle;
  try {
    const picture = await framePicture(Number(el.dataset.n));
    if (!phone.opened || phone.opened.handle !== handle) return;
    if (!picture) {
      el.classList.add('in-video');
      el.title += ' (colour in rgb.mp4)';
      return;
    }
    const url = URL.createObjectURL(picture);
    phone.urls.push(url);
    el.querySelector('img').src = url;
  } catch (err) {
    el.classList.add('failed');
    el.title = err.message;
  }
}

/** A click on a thumbnail picks it for the role the radio buttons name, then moves on to the query. */
function pick(n) {
  const role = document.querySelector('input[name="phone-role"]:checked').value;
  $(`phone-${ROLE[role]}`).value = n;
  if (role === 'reference') document.querySelector('input[name="phone-role"][value="query"]').checked = true;
  markPicked();
  showRotation();
}

function markPicked() {
  const [r, q] = ['phone-ref', 'phone-q'].map((id) => $(id).value);
  for (const b of $('phone-strip').children) {
    b.classList.toggle('picked-reference', b.dataset.n === r);
    b.classList.toggle('picked-query', b.dataset.n === q);
  }
}

// ---- The picked frames and the phone's rotation --------------------------------------------------------

/** The frame number typed for a role, checked against the capture's frames. */
function frameOf(role) {
  const text = $(`phone-${ROLE[role]}`).value.trim();
  const n = Number(text);
  const frames = phone.opened.info.frames;
  if (!/^\d+$/.test(text) || !frames.includes(n)) {
    throw new Error(`the ${role} frame "${text}" is not a frame of this capture with depth: its frames are ` +
      `${frames[0]}–${frames[frames.length - 1]} (${frames.length} of them)`);
  }
  return n;
}

const angleOf = (rows) => (Math.acos(Math.min(1, Math.max(-1, (rows[0][0] + rows[1][1] + rows[2][2] - 1) / 2))) * 180) / Math.PI;

/** The phone's rotation between the picked frames, or null (no poses, or a query from elsewhere). */
async function phoneRotation() {
  if ($('phone-q-rgb').files[0]) return null;
  const [reference, query] = [frameOf('reference'), frameOf('query')];
  const rows = await ask('rotation', { handle: phone.opened.handle, reference, query });
  return rows && { rows, reference, query };
}

async function showRotation() {
  const el = $('phone-rotation');
  delete el.dataset.rows;
  $('load-phone').disabled = true;
  try {
    const rot = await phoneRotation();
    if ($('phone-q-rgb').files[0]) el.textContent = 'The query is a picture from elsewhere, so the phone\'s tracking gives no rotation to check against.';
    else if (!rot) el.textContent = 'This capture has no camera poses for these frames: no built-in check.';
    else {
      el.textContent = `The phone's tracking: the camera turned ${angleOf(rot.rows).toFixed(1)}° from frame ${rot.reference} ` +
        `to frame ${rot.query}. For an object that stayed still, that is the rotation the estimate should find.`;
      el.dataset.rows = JSON.stringify(rot.rows);
    }
    el.className = 'note';
    $('load-phone').disabled = false;
  } catch (err) {
    el.textContent = err.message;
    el.className = 'error';
  }
}

// ---- Loading the pair ----------------------------------------------------------------------------------

const fileBytes = async (f) => new Uint8Array(await f.arrayBuffer());
const optionalBytes = async (id) => ($(id).files[0] ? fileBytes($(id).files[0]) : null);

/** Frame n's colour where the capture keeps it only in its video: a still the user gave, or the video's. */
async function stillOf(role, n) {
  const still = $(`phone-${ROLE[role]}-still`).files[0];
  // The still goes to the worker inside the frame's request, past the page's own redrawing (choosePair).
  if (still) return (await decodable(await fileBytes(still))).bytes;
  if (!phone.video) phone.video = ask('video', { handle: phone.opened.handle });
  const video = await phone.video;
  if (!video) throw new Error(`${phone.opened.name} has neither rgb/ frames nor an rgb.mp4: choose a picture of frame ${n} below`);
  const { frames } = phone.opened.info;
  status(`Taking frame ${n} from rgb.mp4…`, 'busy');
  try {
    return await videoFrame(video, n, frames[frames.length - 1] + 1);
  } catch (err) {
    $('phone-stills').hidden = false;
    throw err;
  }
}

/** The capture for a role from frame n: the picture shown in the editor and what the worker builds it from. */
async function fromFrame(role, n) {
  const stored = await framePicture(n);
  const rgb = stored ? await fileBytes(stored) : await stillOf(role, n);
  return {
    phone: { handle: phone.opened.handle, frame: n, rgb: stored ? null : rgb, minConfidence: Number($('phone-confidence').value) },
    rgb,
    mask: await optionalBytes(`phone-${ROLE[role]}-mask`),
  };
}

/** A query picture from elsewhere, with its K (typed, or null: its EXIF gives an approximate one). */
async function otherQuery(file) {
  const k = ['fx', 'fy', 'cx', 'cy'].map((n) => $(`phone-q-${n}`).value.trim());
  if (k.some(Boolean) && !k.every((v) => Number.isFinite(Number.parseFloat(v)))) {
    throw new Error('give all four numbers of the query K (fx, fy, cx, cy, in pixels), or none to approximate it from the picture\'s EXIF');
  }
  return { rgb: await fileBytes(file), mask: await optionalBytes('phone-q-mask'), k: k.some(Boolean) ? k.map(Number.parseFloat) : null };
}

/** The pair as the page's editors take it (see app.js's choosePair); a problem is also shown here. */
async function loadPhone() {
  try {
    return await phonePair();
  } catch (err) {
    status(err.message, 'error');
    throw err;
  }
}

async function phonePair() {
  if (!phone.opened) throw new Error('open a phone capture first');
  status('Reading the picked frames…', 'busy');
  const other = $('phone-q-rgb').files[0];
  const reference = await fromFrame('reference', frameOf('reference'));
  const query = other ? await otherQuery(other) : await fromFrame('query', frameOf('query'));
  const rot = await phoneRotation();
  const frames = other ? `frame ${reference.phone.frame} and a picture from elsewhere` : `frames ${reference.phone.frame} and ${query.phone.frame}`;
  status(`Using ${frames} of ${phone.opened.name}.`, 'ok');
  return {
    pair: { reference, query },
    boxes: { reference: { box: '', note: '' }, query: { box: '', note: '' } },
    gt: rot && rot.rows,
    gtName: { long: 'the phone\'s own rotation (the built-in check for a static object)', short: 'the phone\'s' },
    label: `${frames} of ${phone.opened.name}`,
  };
}

/** The worker was replaced (a run was cancelled): the capture it held is gone. */
export function onWorkerReset() {
  if (!phone.opened) return;
  phone.opened = null;
  phone.frames = new Map();
  $('phone-loaded').hidden = true;
  status(`The cancelled run closed the phone capture: open it again to use its frames.`, 'error');
}

/** Wires the phone inputs; `choose(loader)` loads a pair into the editors (app.js's choosePair). */
export function setupPhone({ worker, choose, busy }) {
  phone.worker = worker;
  $('phone-file').onchange = () => { if ($('phone-file').files[0]) open($('phone-file').files[0]); };
  for (const id of ['phone-ref', 'phone-q']) $(id).onchange = () => { markPicked(); showRotation(); };
  $('phone-q-rgb').onchange = showRotation;
  $('load-phone').onclick = () => { if (!busy()) choose(loadPhone); };
}
