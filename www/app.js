// The page: gathers a pair (the bundled sample or the user's files), lets the user draw a box (and
// include/exclude strokes) on each image, hands them to the worker, which finds the masks, and shows the
// masks, the worker's progress and the result. All computing happens in worker.js. Phone captures have their
// own module (phone/page.js), which hands its pairs to choosePair like the other inputs.
import { onPhoneMessage, onWorkerReset as phoneReset, setupPhone } from './phone/page.js';
import { onEstimate, onRunFailed, onTracked, setupLive } from './live/page.js';
import { askThrough, onAnswer, onWorkerReset as askReset } from './ask.js';
import { openLink, setupRepro, showLinks, showReproduction } from './repro/page.js';
import { agreementText, overlay, setupDrawn, showDrawn } from './result/drawn.js';
import { REDRAWN_WITHOUT_K, decodable } from './picture.js';

const $ = (id) => document.getElementById(id);
const SAMPLE = { dir: 'sample/test/000002', obj: 5, reference: 1107, query: 79 };

const state = {
  pair: null, gt: null, gtName: null, isSample: false, source: null, useGpu: false, timer: null, busy: false,
  wasmReady: false, // the worker has its wasm running
  // The worker, behind a handle the page's modules keep: a cancel replaces the worker inside.
  worker: { current: null, postMessage(m, transfer) { if (transfer) this.current.postMessage(m, transfer); else this.current.postMessage(m); } },
  sampleMasks: null, // the sample's ground-truth mask PNGs, used when the checkbox asks for them
  fault: null, // ?fault=gpu-lost: the GPU device destroyed before each run on it; ?fault=gpu-oom: 8 MiB for render targets (faults a test injects)
  params: new URLSearchParams(location.search),
  liveQuery: false, // the query is a frame frozen in the live section
  seq: 0, // ids of mask requests: the worker answers each, the page keeps the latest per image
  editors: {},
  scoredAgainst: { gt: null, gtName: null }, // the ground truth the running estimate is scored against
  presetBoxes: null, // {reference, query} boxes "x,y,w,h" a link gives the sample
};
const WHICH = ['reference', 'query'];
const NAME = { reference: 'reference', query: 'query' };

// ---- WebGPU availability -------------------------------------------------------------------------------

async function checkGpu() {
  const el = $('gpu');
  if (!('gpu' in navigator)) {
    el.textContent = 'This browser has no WebGPU (navigator.gpu is missing), so refpose runs on the CPU: ' +
      'expect a slower search. WebGPU comes with Chrome or Edge 113+, Safari 26+ and Firefox 141+ on Windows; ' +
      'Chromium on Linux needs --enable-unsafe-webgpu.';
    el.className = 'warning';
    return false;
  }
  const adapter = await navigator.gpu.requestAdapter().catch(() => null);
  if (!adapter) {
    el.textContent = 'WebGPU is present but offers no adapter (blocked GPU or driver), so refpose runs on ' +
      'the CPU: expect a slower search. Check chrome://gpu, or enable WebGPU in the browser settings.';
    el.className = 'warning';
    return false;
  }
  const info = adapter.info || {};
  const name = [info.vendor, info.architecture, info.description].filter(Boolean).join(' ') || 'an adapter';
  el.textContent = `WebGPU: ${name}${adapter.isFallbackAdapter ? ' (a software fallback: slow)' : ''}.`;
  el.className = 'note';
  return true;
}

// ---- Gathering a pair ----------------------------------------------------------------------------------

async function fetchBytes(path) {
  const res = await fetch(path);
  if (!res.ok) throw new Error(`cannot fetch ${path} (HTTP ${res.status})`);
  return new Uint8Array(await res.arrayBuffer());
}

async function fetchJson(path) {
  return JSON.parse(new TextDecoder().decode(await fetchBytes(path)));
}

const pad = (n) => String(n).padStart(6, '0');
const kOf = (camK) => [camK[0], camK[4], camK[2], camK[5]];

/** Rotation rows of a BOP cam_R_m2c (row-major 9). */
const rowsOf = (r) => [r.slice(0, 3), r.slice(3, 6), r.slice(6, 9)];
const mul = (a, b) => a.map((row) => [0, 1, 2].map((j) => row.reduce((s, v, k) => s + v * b[k][j], 0)));
const transpose = (a) => [0, 1, 2].map((i) => a.map((row) => row[i]));
const geodesicDeg = (a, b) => {
  const m = mul(transpose(a), b);
  const c = Math.min(1, Math.max(-1, (m[0][0] + m[1][1] + m[2][2] - 1) / 2));
  return (Math.acos(c) * 180) / Math.PI;
};

async function loadSample() {
  const { dir, obj, reference, query } = SAMPLE;
  const [camera, gt] = await Promise.all([fetchJson(`${dir}/scene_camera.json`), fetchJson(`${dir}/scene_gt.json`)]);
  const instance = (im) => {
    const i = gt[im].findIndex((e) => e.obj_id === obj);
    if (i < 0) throw new Error(`the sample has no object ${obj} in image ${im}`);
    return i;
  };
  const [ri, qi] = [instance(reference), instance(query)];
  const [rgb, depth, mask, qRgb, qMask] = await Promise.all([
    fetchBytes(`${dir}/rgb/${pad(reference)}.png`),
    fetchBytes(`${dir}/depth_render/${pad(reference)}.png`),
    fetchBytes(`${dir}/mask_visib/${pad(reference)}_${pad(ri)}.png`),
    fetchBytes(`${dir}/rgb/${pad(query)}.png`),
    fetchBytes(`${dir}/mask_visib/${pad(query)}_${pad(qi)}.png`),
  ]);
  // The preset boxes are BOP's bbox_visib of each image (what `refpose eval --masks box` takes as the
  // user's box), or where the sample lacks scene_gt_info.json, the tight boxes of its ground-truth masks;
  // the masks also score the masks found from the boxes.
  const [refGt, qGt, info] = await Promise.all([maskOf(mask), maskOf(qMask), fetchJson(`${dir}/scene_gt_info.json`).catch(() => null)]);
  state.sampleMasks = { reference: { png: mask, ...refGt }, query: { png: qMask, ...qGt } };
  const gtMasks = $('sample-gt-masks').checked;
  const rc = camera[reference];
  const relative = mul(rowsOf(gt[query][qi].cam_R_m2c), transpose(rowsOf(gt[reference][ri].cam_R_m2c)));
  const preset = (which, param, im, i, gtMask) => {
    const given = (state.presetBoxes && state.presetBoxes[which]) || state.params.get(param);
    if (given) return { box: given, note: 'from the link' };
    const visib = info && info[im] && info[im][i] && info[im][i].bbox_visib;
    return visib
      ? { box: visib.join(','), note: 'preset: the sample\'s bbox_visib (BOP\'s box of the visible object)' }
      : { box: tightBox(gtMask).join(','), note: 'preset: the tight box of the sample\'s ground-truth mask' };
  };
  const boxes = { reference: preset('reference', 'rbox', reference, ri, refGt), query: preset('query', 'qbox', query, qi, qGt) };
  return {
    pair: {
      reference: { rgb, depth, mask: gtMasks ? mask : null, unit: rc.depth_scale / 1000, k: kOf(rc.cam_K) },
      query: { rgb: qRgb, mask: gtMasks ? qMask : null, k: kOf(camera[query].cam_K) },
    },
    boxes,
    gt: relative,
    gtName: { long: 'the sample\'s ground truth', short: 'GT' },
    label: `the bundled sample (object ${obj}, reference ${reference}, query ${query}; ` +
      `ground-truth rotation ${geodesicDeg(relative, [[1, 0, 0], [0, 1, 0], [0, 0, 1]]).toFixed(1)}°), ` +
      (gtMasks ? 'with its ground-truth masks' : 'with boxes only (no masks)'),
  };
}

/** A mask PNG decoded by the browser: {width, height, data} with data 1 where the pixel is white. */
async function maskOf(png) {
  const bitmap = await createImageBitmap(new Blob([png], { type: 'image/png' }));
  const c = document.createElement('canvas');
  c.width = bitmap.width;
  c.height = bitmap.height;
  const ctx = c.getContext('2d', { willReadFrequently: true });
  ctx.drawImage(bitmap, 0, 0);
  const rgba = ctx.getImageData(0, 0, c.width, c.height).data;
  const data = new Uint8Array(c.width * c.height);
  for (let i = 0; i < data.length; i++) data[i] = rgba[4 * i] > 127 ? 1 : 0;
  return { width: c.width, height: c.height, data };
}

/** The tight box [x, y, w, h] of a mask's set pixels. */
function tightBox({ width, height, data }) {
  let [x0, y0, x1, y1] = [width, height, -1, -1];
  for (let y = 0; y < height; y++) {
    for (let x = 0; x < width; x++) {
      if (data[y * width + x]) {
        x0 = Math.min(x0, x); x1 = Math.max(x1, x);
        y0 = Math.min(y0, y); y1 = Math.max(y1, y);
      }
    }
  }
  if (x1 < 0) throw new Error('the sample\'s ground-truth mask is empty');
  return [x0, y0, x1 - x0 + 1, y1 - y0 + 1];
}

async function fileBytes(id, what) {
  const f = $(id).files[0];
  if (!f) throw new Error(`choose the ${what}`);
  if (f.size > 200 * 1024 * 1024) throw new Error(`the ${what} is ${(f.size / 1e6).toFixed(0)} MB: at most 200 MB`);
  return new Uint8Array(await f.arrayBuffer());
}

function kFrom(prefix, what) {
  const k = ['fx', 'fy', 'cx', 'cy'].map((n) => Number.parseFloat($(`${prefix}-${n}`).value));
  if (k.some((v) => !Number.isFinite(v))) throw new Error(`give all four numbers of the ${what} K (fx, fy, cx, cy, in pixels)`);
  return k;
}

/** The query's own K, or null where none is typed in (the worker approximates it from the photo's EXIF). */
function queryK() {
  const typed = ['fx', 'fy', 'cx', 'cy'].some((n) => $(`q-${n}`).value.trim());
  return typed ? kFrom('q', 'query') : null;
}

async function optionalFileBytes(id, what) {
  return $(id).files[0] ? fileBytes(id, what) : null;
}

/** The name and size of the file chosen in field `id` (null for none). */
function fileMeta(id) {
  const f = $(id).files[0];
  return f ? { name: f.name, bytes: f.size } : null;
}

async function loadOwn() {
  const k = kFrom('ref', 'reference');
  const unit = Number.parseFloat($('ref-unit').value);
  if (!(unit > 0)) throw new Error('give the depth unit in metres per raw value (0.001 for millimetres)');
  const queryKGiven = $('q-same-k').checked ? k : queryK();
  return {
    // What a link to these files once published needs besides their addresses.
    source: {
      kind: 'own',
      reference: { rgb: fileMeta('ref-rgb'), depth: fileMeta('ref-depth'), mask: fileMeta('ref-mask'), unit, k },
      query: { rgb: fileMeta('q-rgb'), mask: fileMeta('q-mask'), k: queryKGiven },
    },
    pair: {
      reference: {
        rgb: await fileBytes('ref-rgb', 'reference RGB image'),
        depth: await fileBytes('ref-depth', 'reference depth PNG'),
        mask: await optionalFileBytes('ref-mask', 'reference mask'),
        unit,
        k,
      },
      query: {
        rgb: await fileBytes('q-rgb', 'query RGB image'),
        mask: await optionalFileBytes('q-mask', 'query mask'),
        k: queryKGiven,
      },
    },
    boxes: { reference: { box: '', note: '' }, query: { box: '', note: '' } },
    gt: null,
    label: 'your captures',
  };
}

/** Loads a pair (`loader` gives it); whether it loaded. */
async function choosePair(loader) {
  showError(null);
  state.liveQuery = false;
  try {
    const { pair, gt, gtName, label, boxes, source } = await loader();
    // Whichever way a picture came (the form, a phone page's photo, a files link), one the worker's decoder
    // cannot read is drawn again by the browser where it can; a query K still to come from its EXIF cannot.
    for (const w of WHICH) {
      const picture = await decodable(pair[w].rgb);
      if (picture.redrawn && pair[w].k === null) throw new Error(REDRAWN_WITHOUT_K);
      pair[w].rgb = picture.bytes;
    }
    // Names this loading of the files: the worker decodes them once and segments them for each box.
    const files = ++state.seq;
    for (const w of WHICH) pair[w].files = files;
    // gt: the rotation the estimate is scored against, where the pair has one; gtName: {long, short} names it.
    // source: where the files came from, for links: {kind: 'own', ...names and sizes} or {kind: 'files',
    // inputs} (a files link's), null for the sample, a phone capture or a frozen frame.
    Object.assign(state, { pair, gt, gtName: gt ? gtName : null, isSample: loader === loadSample, source: source || null });
    if (!state.isSample) state.sampleMasks = null;
    $('editors').hidden = false;
    // Both pictures are shown before a failure is: the other one's mask request, once shown, clears the
    // page's message (requestMask), which would hide the error.
    const shown = await Promise.allSettled(WHICH.map((w) => showImage(w, pair[w].rgb, boxes[w])));
    const failed = shown.find((s) => s.status === 'rejected');
    if (failed) throw failed.reason;
    $('pair-status').textContent = `Loaded ${label}.`;
    $('run').disabled = false;
    markUsable();
    return true;
  } catch (e) {
    showError(e.message);
    return false;
  }
}

/** The pair of the current reference and a frame frozen in the live section (PNG bytes, its K;
 * `queryBox`, "x,y,w,h", where a lost track asks for a full estimate); whether it loaded. */
async function freezeQuery(png, k, kNote, queryBox = '') {
  if (!state.pair || state.busy) {
    showError('Load a reference first (the sample or your own), then freeze a frame.');
    return false;
  }
  const reference = state.pair.reference;
  const box = state.editors.reference.box || '';
  const loaded = await choosePair(async () => ({
    pair: { reference: { ...reference }, query: { rgb: png, mask: null, k } },
    gt: null,
    label: `the reference and a frozen frame (K ${kNote})`,
    boxes: { reference: { box, note: '' }, query: { box: queryBox, note: queryBox ? 'where the lost object\'s colours are' : '' } },
  }));
  state.liveQuery = loaded;
  return loaded;
}

// ---- Boxes, strokes and masks --------------------------------------------------------------------------

/** What a drag does: "box", "include" or "exclude". */
const tool = () => document.querySelector('input[name="tool"]:checked').value;

function makeEditor(which, prefix) {
  const fig = $(`ed-${which}`);
  const ed = {
    which,
    base: fig.querySelector('canvas.base'),
    top: fig.querySelector('canvas.top'),
    boxInput: $(`${prefix}-box`),
    boxNote: $(`${prefix}-box-note`),
    seg: $(`${prefix}-seg`),
    bitmap: null,
    width: 0,
    height: 0,
    box: '', // the box as the user gave it, "x,y,w,h" (checked by the worker)
    strokes: [], // {kind: 'include' | 'exclude', radius, points: [[x, y], ...]} in image pixels
    drag: null,
    id: 0, // the latest mask request
    mask: null, // {width, height, data} from the worker, 255 = object
    maskLayer: null,
    segmentedBox: null,
  };
  ed.top.addEventListener('pointerdown', (e) => onPointerDown(ed, e));
  ed.top.addEventListener('pointermove', (e) => onPointerMove(ed, e));
  ed.top.addEventListener('pointerup', (e) => onPointerUp(ed, e));
  ed.top.addEventListener('pointercancel', (e) => {
    if (ed.drag && e.pointerId === ed.drag.pointer) { ed.drag = null; drawTop(ed); }
  });
  ed.boxInput.addEventListener('change', () => setBox(which, ed.boxInput.value.trim()));
  $(`${prefix}-clear`).onclick = () => {
    if (state.busy || !ed.strokes.length) return;
    ed.strokes = [];
    drawTop(ed);
    requestMask(which);
  };
  return ed;
}

async function showImage(which, bytes, { box, note }) {
  const ed = state.editors[which];
  // The browser applies the EXIF orientation, as the Rust decoder does, so both see the same pixels.
  const bitmap = await createImageBitmap(new Blob([bytes]), { imageOrientation: 'from-image' })
    .catch(() => { throw new Error(`the ${NAME[which]} RGB image is not a picture this browser can read: give a JPEG or PNG (an iPhone's HEIC photo: share or export it as JPEG)`); });
  Object.assign(ed, { bitmap, width: bitmap.width, height: bitmap.height, strokes: [], mask: null, maskLayer: null, segmentedBox: null });
  for (const c of [ed.base, ed.top]) { c.width = ed.width; c.height = ed.height; }
  ed.boxNote.textContent = box ? note : '';
  setBox(which, box, { keepNote: true });
}

/** Sets an image's box ("x,y,w,h" in image pixels, or '' for none) and finds its mask again. A drag, the
 * box field, the sample's presets and the test all come through here. */
function setBox(which, box, { keepNote = false } = {}) {
  const ed = state.editors[which];
  if (state.busy) { ed.boxInput.value = ed.box; return; }
  ed.box = box;
  ed.boxInput.value = box;
  if (!keepNote) ed.boxNote.textContent = '';
  drawTop(ed);
  requestMask(which);
}

/** A box's numbers when it is four integers (for drawing; the worker says what is wrong with others). */
function boxNumbers(box) {
  const v = box.split(',').map((p) => p.trim());
  return v.length === 4 && v.every((p) => /^-?\d+$/.test(p)) ? v.map(Number) : null;
}

/** The pixel under a pointer, in image coordinates (the canvas is scaled to the display). */
function imagePoint(ed, e) {
  const r = ed.top.getBoundingClientRect();
  const x = ((e.clientX - r.left) * ed.width) / r.width;
  const y = ((e.clientY - r.top) * ed.height) / r.height;
  return [Math.min(Math.max(x, 0), ed.width - 1e-3), Math.min(Math.max(y, 0), ed.height - 1e-3)];
}

function onPointerDown(ed, e) {
  if (state.busy || !ed.bitmap || e.button > 0 || !e.isPrimary || ed.drag) return;
  e.preventDefault();
  ed.top.setPointerCapture(e.pointerId);
  const p = imagePoint(ed, e);
  const kind = tool();
  if (kind === 'box') {
    ed.drag = { kind, pointer: e.pointerId, from: p, to: p };
  } else {
    // A brush about 8 display pixels in radius, whatever the image's resolution.
    const radius = Math.max(1, (8 * ed.width) / ed.top.getBoundingClientRect().width);
    ed.drag = { kind, pointer: e.pointerId, stroke: { kind, radius, points: [p] } };
  }
  drawTop(ed);
}

function onPointerMove(ed, e) {
  if (!ed.drag || e.pointerId !== ed.drag.pointer) return;
  const p = imagePoint(ed, e);
  if (ed.drag.kind === 'box') ed.drag.to = p;
  else ed.drag.stroke.points.push(p);
  drawTop(ed);
}

function onPointerUp(ed, e) {
  const drag = ed.drag;
  if (!drag || e.pointerId !== drag.pointer) return;
  ed.drag = null;
  if (drag.kind === 'box') {
    drag.to = imagePoint(ed, e);
    // Every pixel between the two corners, both included: a click is a 1x1 box (and refused as too small).
    const [x0, x1] = [drag.from[0], drag.to[0]].map(Math.floor).sort((a, b) => a - b);
    const [y0, y1] = [drag.from[1], drag.to[1]].map(Math.floor).sort((a, b) => a - b);
    setBox(ed.which, [x0, y0, x1 - x0 + 1, y1 - y0 + 1].join(','));
  } else {
    ed.strokes.push(drag.stroke);
    drawTop(ed);
    requestMask(ed.which);
  }
}

function strokePath(ctx, s) {
  ctx.lineWidth = 2 * s.radius;
  ctx.lineCap = 'round';
  ctx.lineJoin = 'round';
  ctx.beginPath();
  ctx.moveTo(...s.points[0]);
  for (const p of s.points.slice(1)) ctx.lineTo(...p);
  ctx.stroke();
  ctx.beginPath();
  ctx.arc(...s.points[0], s.radius, 0, 2 * Math.PI);
  ctx.fill();
}

const STROKE_COLOUR = { include: 'rgba(0, 200, 60, 0.7)', exclude: 'rgba(230, 30, 30, 0.7)' };

/** The box, the strokes and the drag in progress, over the image. */
function drawTop(ed) {
  const ctx = ed.top.getContext('2d');
  ctx.clearRect(0, 0, ed.width, ed.height);
  const px = ed.width / Math.max(1, ed.top.getBoundingClientRect().width); // image pixels per display pixel
  for (const s of [...ed.strokes, ...(ed.drag && ed.drag.stroke ? [ed.drag.stroke] : [])]) {
    ctx.strokeStyle = ctx.fillStyle = STROKE_COLOUR[s.kind];
    strokePath(ctx, s);
  }
  const rect = (b, colour, dash) => {
    ctx.setLineDash(dash.map((d) => d * px));
    ctx.strokeStyle = colour;
    ctx.lineWidth = 2 * px;
    ctx.strokeRect(b[0], b[1], b[2], b[3]);
    ctx.setLineDash([]);
  };
  const grown = ed.segmentedBox && ed.segmentedBox !== ed.box ? boxNumbers(ed.segmentedBox) : null;
  if (grown) rect(grown, 'rgba(255, 220, 0, 0.9)', [4, 4]);
  const b = ed.drag && ed.drag.kind === 'box'
    ? [Math.min(ed.drag.from[0], ed.drag.to[0]), Math.min(ed.drag.from[1], ed.drag.to[1]),
      Math.abs(ed.drag.to[0] - ed.drag.from[0]), Math.abs(ed.drag.to[1] - ed.drag.from[1])]
    : boxNumbers(ed.box);
  if (b) rect(b, 'rgba(255, 220, 0, 1)', []);
}

/** The image with the mask over it: the object tinted, its outline drawn. */
function drawBase(ed) {
  const ctx = ed.base.getContext('2d');
  ctx.drawImage(ed.bitmap, 0, 0);
  if (ed.maskLayer) ctx.drawImage(ed.maskLayer, 0, 0, ed.width, ed.height);
}

function maskLayer({ width, height, data }) {
  const c = document.createElement('canvas');
  c.width = width;
  c.height = height;
  const img = new ImageData(width, height);
  const px = new Uint32Array(img.data.buffer); // one RGBA pixel each, in the machine's (little) byte order
  const rgba = (r, g, b, a) => (r | (g << 8) | (b << 16) | (a << 24)) >>> 0;
  const [outline, inside] = [rgba(0, 255, 255, 255), rgba(0, 140, 255, 110)];
  const on = (x, y) => x >= 0 && y >= 0 && x < width && y < height && data[y * width + x] > 0;
  for (let y = 0; y < height; y++) {
    for (let x = 0; x < width; x++) {
      if (!on(x, y)) continue;
      const edge = !on(x - 1, y) || !on(x + 1, y) || !on(x, y - 1) || !on(x, y + 1);
      px[y * width + x] = edge ? outline : inside;
    }
  }
  c.getContext('2d').putImageData(img, 0, 0);
  return c;
}

/** The strokes of one kind as one byte per image pixel (1 = marked), or null without any. */
function strokeBytes(ed, kind) {
  const strokes = ed.strokes.filter((s) => s.kind === kind);
  if (!strokes.length) return null;
  const c = document.createElement('canvas');
  c.width = ed.width;
  c.height = ed.height;
  const ctx = c.getContext('2d', { willReadFrequently: true });
  ctx.strokeStyle = ctx.fillStyle = '#fff';
  for (const s of strokes) strokePath(ctx, s);
  const rgba = ctx.getImageData(0, 0, ed.width, ed.height).data;
  const out = new Uint8Array(ed.width * ed.height);
  for (let i = 0; i < out.length; i++) out[i] = rgba[4 * i + 3] > 127 ? 1 : 0;
  return out;
}

/** What the worker needs to build one capture: the files, the box and the strokes. */
function captureOf(which) {
  const ed = state.editors[which];
  return { ...state.pair[which], box: ed.box, include: strokeBytes(ed, 'include'), exclude: strokeBytes(ed, 'exclude') };
}

function setSeg(ed, text, kind) {
  ed.seg.textContent = text;
  ed.seg.className = kind === 'error' ? 'seg error' : 'seg note';
  ed.seg.dataset.state = kind;
}

function requestMask(which) {
  const ed = state.editors[which];
  if (!state.busy) showError(null); // a message from a run before this change
  ed.mask = null;
  ed.maskLayer = null;
  ed.segmentedBox = null;
  ed.id = ++state.seq;
  if (ed.bitmap) drawBase(ed);
  drawTop(ed);
  if (!state.pair[which].mask && !ed.box) {
    setSeg(ed, `Drag a box around the object on the ${NAME[which]} image${state.isSample ? '' : ' (or choose its mask file)'}.`, 'none');
    return;
  }
  setSeg(ed, state.pair[which].mask ? 'reading the uploaded mask…' : 'finding the mask in the box…', 'busy');
  state.worker.postMessage({ type: 'segment', which, id: ed.id, capture: captureOf(which), semantic: $('semantic').checked });
}

function onMask(m) {
  const ed = state.editors[m.which];
  if (m.id !== ed.id) return; // an answer to an earlier box
  if (m.type === 'mask-error') {
    setSeg(ed, m.message, 'error');
    return;
  }
  ed.mask = { width: m.width, height: m.height, data: m.mask };
  ed.maskLayer = maskLayer(ed.mask);
  ed.segmentedBox = m.box || null;
  drawBase(ed);
  drawTop(ed);
  const pixels = m.mask.reduce((n, v) => n + (v > 0), 0);
  let text = m.box
    ? `mask: ${pixels} pixels found from the box${m.box !== ed.box ? ` (grown to ${m.box} to hold the strokes)` : ''}` +
      `${ed.strokes.length ? ` and ${ed.strokes.length} stroke${ed.strokes.length > 1 ? 's' : ''}` : ''}` +
      `${m.withPrior ? ', helped by the reference\'s semantic features' : ''} in ${m.seconds.toFixed(2)} s`
    : `mask: ${state.isSample ? 'the sample\'s ground-truth mask' : 'the uploaded file'}, ${pixels} pixels (it wins over a box)`;
  const gt = state.isSample && state.sampleMasks ? state.sampleMasks[m.which] : null;
  if (gt && m.box && gt.width === m.width && gt.height === m.height) {
    const iou = maskIou(m.mask, gt.data);
    ed.seg.dataset.iou = String(iou);
    text += `; IoU with the sample's ground-truth mask ${iou.toFixed(3)}`;
  } else {
    delete ed.seg.dataset.iou;
  }
  ed.seg.dataset.pixels = String(pixels);
  if (m.kHow) text += `; K: ${m.kHow}`;
  setSeg(ed, text + '.', 'ok');
}

function maskIou(a, b) {
  let inter = 0;
  let union = 0;
  for (let i = 0; i < a.length; i++) {
    const [x, y] = [a[i] > 0, b[i] > 0];
    inter += x && y;
    union += x || y;
  }
  return union ? inter / union : 0;
}

// ---- Running -------------------------------------------------------------------------------------------

function showError(message) {
  $('error').hidden = !message;
  $('error').textContent = message || '';
}

function setBusy(busy) {
  state.busy = busy;
  $('run').disabled = busy;
  $('sample-gt-masks').disabled = busy;
  for (const w of WHICH) {
    $(w === 'reference' ? 'ref-box' : 'q-box').disabled = busy;
    $(w === 'reference' ? 'ref-clear' : 'q-clear').disabled = busy;
  }
  $('load-sample').disabled = busy;
  $('load-own').disabled = busy;
  $('load-phone').disabled = busy;
  $('progress').hidden = !busy;
  clearInterval(state.timer);
  if (busy) {
    const t0 = performance.now();
    const tick = () => { $('elapsed').textContent = `${((performance.now() - t0) / 1000).toFixed(0)} s`; };
    tick();
    state.timer = setInterval(tick, 500);
  }
}

/** Starts the worker on a run or a reproduction, the page busy until its result or error. */
function start(message) {
  showError(null);
  $('cancelled').hidden = true;
  state.scoredAgainst = message.type === 'run' ? { gt: state.gt, gtName: state.gtName } : { gt: null, gtName: null };
  setBusy(true);
  $('result').hidden = true;
  $('stage').textContent = 'starting…';
  $('bar').value = 0;
  state.worker.postMessage({ ...message, workers: Number($('workers').value) || 1 });
}

/** The device a run asks for: the one chosen, or the CPU without WebGPU. */
const device = () => (state.useGpu ? $('device').value : 'cpu');

/** Whether either image has brush strokes (links do not state them). */
function hasStrokes() {
  return WHICH.some((w) => state.editors[w].strokes.length);
}

/** An image's object as a files link states it: its mask file (`file`, or null) or its box. */
function objectOf(which, file) {
  if (file) return { kind: 'mask', file };
  return { kind: 'box', rect: state.editors[which].box.split(',').map(Number) };
}

/** The configuration as a link states it: a name or a configuration's JSON. */
function linkConfig() {
  const value = $('config').value;
  return value.trim().startsWith('{') ? JSON.parse(value) : value;
}

/** The inputs of this run as a link states them: the sample's, or a files link's (with the boxes as they
 * are now); null where a link would not rerun this run (its strokes are not in links; a user's own
 * files need their published addresses, filesLink). */
function linkInputs() {
  if (hasStrokes()) return null;
  if (state.source && state.source.kind === 'files') {
    const { reference, query } = state.source.inputs;
    const object = (w, o) => (o.kind === 'mask' ? o : objectOf(w, null));
    return {
      kind: 'files', config: linkConfig(), semantic: $('semantic').checked,
      reference: { ...reference, object: object('reference', reference.object) },
      query: { ...query, object: object('query', query.object) },
    };
  }
  if (!state.isSample) return null;
  const boxOf = (w) => state.editors[w].box.split(',').map(Number);
  return {
    kind: 'sample',
    config: linkConfig(),
    semantic: $('semantic').checked,
    masks: $('sample-gt-masks').checked ? { kind: 'gt' } : { kind: 'boxes', reference: boxOf('reference'), query: boxOf('query') },
  };
}

/** The inputs of a link to the user's own files of this run once they are published in the folder at
 * `base` (each file at `base` + its name), or why there can be none. */
function filesLink(base) {
  const src = state.source;
  if (!src || src.kind !== 'own') return { error: 'a link to files is made for a run on your own captures (section 1)' };
  if (hasStrokes()) return { error: 'brush strokes are not in links: clear them and run again' };
  const folder = base.endsWith('/') ? base : `${base}/`;
  const at = (f) => f && { url: new URL(encodeURIComponent(f.name), folder).href, bytes: f.bytes };
  const r = src.reference;
  const q = src.query;
  const names = [r.rgb, r.depth, r.mask, q.rgb, q.mask].filter(Boolean).map((f) => f.name);
  if (new Set(names).size !== names.length) return { error: `the files need distinct names in one folder (${names.join(', ')})` };
  return {
    inputs: {
      kind: 'files', config: linkConfig(), semantic: $('semantic').checked,
      reference: { rgb: at(r.rgb), depth: at(r.depth), unit: r.unit, k: r.k, object: objectOf('reference', at(r.mask)) },
      query: { rgb: at(q.rgb), k: q.k, object: objectOf('query', at(q.mask)) },
    },
  };
}

/** Stops the run at once: the worker is dropped and a fresh one started (the wasm and the model come
 * from the browser's cache), which finds the masks again from the boxes the page still has. */
function cancel() {
  if (!state.busy) return;
  const t0 = performance.now();
  state.worker.current.terminate();
  state.wasmReady = false;
  startWorker();
  phoneReset();
  askReset();
  onEstimate(false);
  setBusy(false);
  if (state.pair) for (const w of WHICH) requestMask(w);
  if ($('semantic').checked) state.worker.postMessage({ type: 'model' });
  $('cancelled').hidden = false;
  $('cancelled').textContent = `Cancelled: the run was stopped in ${Math.round(performance.now() - t0)} ms. ` +
    'The page is ready for the next run.';
  $('cancelled').dataset.ms = String(performance.now() - t0);
}

/** Estimates the loaded pair; `expect` is the result a link states, to compare the new one with; with
 * `restart`, the estimate of a frozen frame goes to the tracker the worker holds (a lost track's full
 * search) instead of starting a new one. Whether the run started. */
function run(expect = null, { restart = false } = {}) {
  if (!state.pair) return false;
  showError(null);
  for (const w of WHICH) {
    if (!state.pair[w].mask && !state.editors[w].box) {
      showError(`Drag a box around the object on the ${NAME[w]} image (or choose its mask file) first.`);
      return false;
    }
  }
  start({
    type: 'run',
    // Copied to the worker, so the pair can run again; the ids let it reuse the masks it found already.
    pair: { reference: captureOf('reference'), query: captureOf('query') },
    ids: { reference: state.editors.reference.id, query: state.editors.query.id },
    config: $('config').value,
    semantic: $('semantic').checked,
    device: device(),
    live: state.liveQuery,
    restart,
    fault: state.fault,
    link: linkInputs(),
    expect,
  });
  return true;
}

/** Sets the page as a sample link's state says, loads the sample and runs it against its result. */
async function openSample(link) {
  const { masks } = link.inputs;
  useLinkSettings(link);
  $('sample-gt-masks').checked = masks.kind === 'gt';
  state.presetBoxes = masks.kind === 'boxes' ? { reference: masks.reference.join(','), query: masks.query.join(',') } : null;
  await choosePair(loadSample);
  state.presetBoxes = null;
  if (state.pair) run(link.expect);
}

/** Sets the page as a files link's state says, loads the files fetched for it (`bytes`, by what each is)
 * and runs them against its result. */
async function openFiles(link, bytes) {
  const { reference, query } = link.inputs;
  useLinkSettings(link);
  const boxOf = (o) => (o.kind === 'box' ? { box: o.rect.join(','), note: 'from the link' } : { box: '', note: '' });
  const hosts = [...new Set(Object.values(bytes).map((f) => f.host))].join(', ');
  await choosePair(async () => ({
    pair: {
      reference: {
        rgb: bytes['reference RGB'].bytes, depth: bytes['reference depth'].bytes,
        mask: bytes['reference mask']?.bytes ?? null, unit: reference.unit, k: reference.k,
      },
      query: { rgb: bytes['query RGB'].bytes, mask: bytes['query mask']?.bytes ?? null, k: query.k },
    },
    boxes: { reference: boxOf(reference.object), query: boxOf(query.object) },
    gt: null,
    label: `the files the link names (from ${hosts})`,
    source: { kind: 'files', inputs: link.inputs },
  }));
  if (state.pair) run(link.expect);
}

/** The settings a sample or files link states: its configuration, semantic maps and device. */
function useLinkSettings(link) {
  const { config, semantic } = link.inputs;
  setConfig(typeof config === 'string' ? config : JSON.stringify(config));
  $('semantic').checked = semantic;
  if (state.useGpu) $('device').value = link.device;
}

/** Chooses a configuration by name, or a configuration's JSON (a link's). */
function setConfig(config) {
  if (config.trim().startsWith('{')) $('config').add(new Option('custom, from the link', config, true, true));
  else $('config').value = config;
}

function onMessage(e) {
  const m = e.data;
  if (m.type === 'phone-reply' || m.type === 'phone-progress') {
    onPhoneMessage(m);
  } else if (m.type === 'mask' || m.type === 'mask-error') {
    onMask(m);
  } else if (m.type === 'tracked') {
    onTracked(m);
  } else if (m.type === 'download') {
    onDownload(m);
  } else if (m.type === 'ready') {
    onReady(m);
  } else if (m.type === 'load-error') {
    onLoadError(m);
  } else if (m.type === 'progress') {
    $('stage').textContent = m.stage + '…';
    $('bar').value = m.fraction;
  } else if (m.type === 'error') {
    setBusy(false);
    showError(m.message);
    onRunFailed(m.message);
  } else if (m.type === 'answer') {
    onAnswer(m);
  } else if (m.type === 'result') {
    setBusy(false);
    showResult(m);
    showDrawn(m);
    showLinks(m);
    showReproduction(m);
    onEstimate(m.tracker, m.restart);
  }
}

// ---- Showing the result --------------------------------------------------------------------------------

function draw(id, pic) {
  const c = $(id);
  if (!pic) {
    c.closest('figure').hidden = true;
    return;
  }
  c.closest('figure').hidden = false;
  c.width = pic.width;
  c.height = pic.height;
  c.getContext('2d').putImageData(new ImageData(new Uint8ClampedArray(pic.rgba), pic.width, pic.height), 0, 0);
}

function showResult({ summary, pictures, mesh, times, kHow, workers }) {
  // A reproduction's pair is the bundle's, which has no ground truth here.
  const { gt, gtName } = state.scoredAgainst;
  const rot = summary.relative_rotation;
  const err = gt ? geodesicDeg(rot.rows, gt) : null;
  $('headline').textContent = `Turned ${rot.angle_deg.toFixed(1)}° about (${rot.axis.map((v) => v.toFixed(3)).join(', ')})` +
    (err === null ? '' : ` — ${err.toFixed(2)}° from ${gtName.long}`);
  $('check').hidden = err === null;
  $('check').textContent = err === null ? '' : `${gtName.long[0].toUpperCase()}${gtName.long.slice(1)}: a ` +
    `${geodesicDeg(gt, [[1, 0, 0], [0, 1, 0], [0, 0, 1]]).toFixed(1)}° turn; the estimate is ${err.toFixed(2)}° from it.`;
  $('k-note').hidden = !kHow;
  $('k-note').textContent = kHow ? `The query's K is approximate (${kHow}; the principal point at the image centre), so the rotation is less exact than with a calibrated K.` : '';
  $('matrix').innerHTML = rot.rows.map((r) => `<tr>${r.map((v) => `<td>${v.toFixed(4)}</td>`).join('')}</tr>`).join('');
  const stages = summary.stages.map((s) => `${s.stage} ${s.candidates} rotations ${s.seconds.toFixed(2)} s`).join('; ');
  $('details').textContent = `Rotation from the reference camera to the query camera (rows). Loss ${summary.loss.toFixed(4)} ` +
    `(search ${summary.init.loss.toFixed(4)}), ${agreementText(summary.agreement)}; ${summary.config.name} search on ${summary.device}${summary.note ? ` (${summary.note})` : ''}` +
    `${summary.device === 'cpu' ? ` on ${workers} worker${workers > 1 ? 's' : ''}` : ''}; ` +
    `mesh ${mesh}; ${stages}; refinement ${summary.refine_seconds.toFixed(2)} s. In this tab: ` +
    Object.entries(times).map(([k, v]) => `${k} ${v.toFixed(2)} s`).join(', ') + '.';
  $('topk').innerHTML = summary.top_k.map((h) => {
    const e = gt ? `, ${geodesicDeg(h.relative_rotation.rows, gt).toFixed(1)}° from ${gtName.short}` : '';
    return `<li>${h.relative_rotation.angle_deg.toFixed(1)}° turn, loss ${h.loss.toFixed(4)}, ${agreementText(h.agreement)}${e}</li>`;
  }).join('');
  const blob = new Blob([JSON.stringify(summary, null, 2)], { type: 'application/json' });
  $('download').href = URL.createObjectURL(blob);
  draw('c-reference', pictures.reference);
  draw('c-query', pictures.query);
  draw('c-render', pictures.render);
  draw('c-overlay', overlay(pictures.query, pictures.render));
  draw('c-ref-sem', pictures.refSem);
  draw('c-q-sem', pictures.qSem);
  $('result').hidden = false;
  $('result').dataset.errorDeg = err === null ? '' : String(err);
  $('result').dataset.initRows = JSON.stringify(summary.init.relative_rotation.rows.flat());
}

// ---- First load: the service worker and the downloads ------------------------------------------------

/** Milliseconds since the page's navigation began. */
const sinceStart = () => Math.round(performance.now());
const mb = (n) => (n / 1e6).toFixed(1);

/** Lets the service worker (sw.js) keep the page, the wasm and the model, so that a second visit starts
 * offline. On a first visit the worker is created only once the service worker controls the page, so that
 * its downloads pass through it and are kept (it waits at most a few seconds for that). */
async function keepForOffline() {
  if (!('serviceWorker' in navigator)) return;
  const sw = navigator.serviceWorker;
  const controlled = sw.controller ? null : new Promise((ok) => sw.addEventListener('controllerchange', ok, { once: true }));
  const registration = await sw.register('sw.js').catch((err) => {
    console.warn(`refpose: no service worker, so no offline copy (${err.message})`);
  });
  // A service worker being installed takes over the page once it runs; one that is already running and
  // does not control the page (after a forced reload) is left so.
  const installing = registration && (registration.installing || registration.waiting);
  if (controlled && installing) {
    const failed = new Promise((ok) => installing.addEventListener('statechange', () => { if (installing.state === 'redundant') ok(); }));
    await Promise.race([controlled, failed, new Promise((ok) => setTimeout(ok, 5000))]);
  }
  $('downloads').dataset.swMs = String(sinceStart());
}

/** A download's progress, as the worker reports it: bytes of total, then the seconds it took. */
function onDownload(m) {
  const row = $(`dl-${m.what}`);
  row.hidden = false;
  const bar = row.querySelector('progress');
  const text = row.querySelector('.dl-text');
  bar.hidden = m.done;
  if (m.total) bar.value = m.loaded / m.total;
  else bar.removeAttribute('value'); // the server did not say how much
  let shown;
  if (m.done) {
    shown = `${mb(m.loaded)} MB in ${m.seconds.toFixed(1)} s${m.what === 'wasm' ? ', starting…' : ''}`;
  } else {
    shown = m.total ? `${mb(m.loaded)} of ${mb(m.total)} MB` : `${mb(m.loaded)} MB`;
    // What the end-to-end test reads: that the page showed a download under way.
    if (!row.dataset.partial) row.dataset.partial = shown;
    row.dataset.updates = String(Number(row.dataset.updates || 0) + 1);
  }
  text.textContent = shown;
  row.dataset.state = m.done ? 'done' : 'loading';
  if (m.what === 'model' && state.busy && !m.done) $('stage').textContent = `downloading the feature model: ${shown}…`;
}

function onReady(m) {
  const row = $('dl-wasm');
  row.querySelector('.dl-text').textContent = row.querySelector('.dl-text').textContent.replace(', starting…', '') +
    `; running ${m.seconds.toFixed(1)} s after the worker started`;
  row.dataset.state = 'ready';
  $('downloads').dataset.readyMs = String(sinceStart());
  state.wasmReady = true;
  markUsable();
}

function onLoadError(m) {
  const row = $(`dl-${m.what}`);
  row.hidden = false;
  row.querySelector('progress').hidden = true;
  row.querySelector('.dl-text').textContent = m.message;
  row.dataset.state = 'error';
  if (m.what === 'wasm') showError(`refpose could not start: ${m.message}`);
}

/** The page is usable once its code runs in the worker and a pair is loaded: a run starts at once. */
function markUsable() {
  if (!state.wasmReady || !state.pair || $('downloads').dataset.usableMs) return;
  $('downloads').dataset.usableMs = String(sinceStart());
}

// ---- Start ---------------------------------------------------------------------------------------------

/** Starts the worker behind the page's stable handle on it (`state.worker`, which a cancel keeps). */
function startWorker() {
  const w = new Worker('worker.js', { type: 'module' });
  w.onmessage = onMessage;
  w.onerror = (e) => { setBusy(false); showError(`the worker failed: ${e.message || 'see the console'}`); };
  state.worker.current = w;
}

async function main() {
  const gpu = checkGpu();
  await keepForOffline();
  startWorker();
  $('cancel').onclick = cancel;
  $('load-sample').onclick = () => choosePair(loadSample);
  $('load-own').onclick = () => choosePair(loadOwn);
  $('run').onclick = () => run();
  state.editors = { reference: makeEditor('reference', 'ref'), query: makeEditor('query', 'q') };
  setupPhone({ worker: state.worker, choose: choosePair, busy: () => state.busy });
  setupLive({ worker: state.worker, freeze: freezeQuery, estimate: () => run(null, { restart: true }), busy: () => state.busy });
  $('sample-gt-masks').onchange = () => {
    if (!state.isSample || !state.sampleMasks || state.busy) return;
    const gtMasks = $('sample-gt-masks').checked;
    for (const w of WHICH) {
      state.pair[w].mask = gtMasks ? state.sampleMasks[w].png : null;
      requestMask(w);
    }
    $('pair-status').textContent = $('pair-status').textContent.replace(/with (its ground-truth masks|boxes only \(no masks\))\./,
      gtMasks ? 'with its ground-truth masks.' : 'with boxes only (no masks).');
  };
  for (const id of ['c-ref-sem', 'c-q-sem', 'c-render', 'c-overlay']) $(id).closest('figure').hidden = true;
  const params = state.params;
  if (params.get('semantic') === '0') $('semantic').checked = false;
  state.useGpu = await gpu;
  if (!state.useGpu) $('device').value = 'cpu';
  if (params.get('masks') === 'gt') $('sample-gt-masks').checked = true;
  // The address's parameters (config: a name or a configuration's JSON) set the page up; a link's hash
  // (repro/page.js) reruns a run and checks its result.
  if (params.get('config')) setConfig(params.get('config'));
  if (['auto', 'gpu', 'cpu'].includes(params.get('device'))) $('device').value = params.get('device');
  if (['gpu-lost', 'gpu-oom'].includes(params.get('fault'))) state.fault = params.get('fault');
  // The field's max is the most CPU workers a search runs on (worker.js's MAX_WORKERS).
  $('workers').value = String(Math.min(Number(params.get('workers')) || navigator.hardwareConcurrency || 1, Number($('workers').max)));
  askThrough(state.worker);
  setupRepro({ busy: () => state.busy, start, openSample, openFiles, filesLink, device });
  setupDrawn();
  const linked = await openLink();
  if (!linked) await choosePair(loadSample);
  // The feature model is downloaded only for semantic maps: once the sample's masks are found if they are
  // on, else when they are turned on.
  const wantModel = () => { if ($('semantic').checked) state.worker.postMessage({ type: 'model' }); };
  $('semantic').onchange = wantModel;
  wantModel();
  if (params.get('run') === '1' && !linked) run();
}

main();
