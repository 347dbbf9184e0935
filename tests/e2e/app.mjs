// End to end in headless Chromium: the web app on 127.0.0.1 estimates the bundled sample's rotation. The
// sample runs with boxes only by default (its preset boxes: BOP's bbox_visib of each image): the
// masks are found from them in the worker.
// - auto: WebGPU is present but software (SwiftShader), so the CPU twins run, and say why; the masks found
//   from the boxes match the ground truth;
// - kernels: the WebGPU kernels and the CPU twins, forced in turn on a small search (tests/e2e/small.json),
//   and the WebGPU device lost before a run (?fault=gpu-lost: the CPU twins carry on and the page says so),
//   give the same rotation and loss; a device with 8 MiB for render targets (?fault=gpu-oom) shrinks its
//   batches, says so, and gives the GPU run's result (to rounding);
// - no-webgpu: a browser without WebGPU says so and runs on the CPU, here with the sample's ground-truth
//   masks (masks=gt), which keeps the uploaded-mask path covered;
// - upload: the sample's files given through the form as a user's own captures (the query as WebP, which
//   the browser draws again for the page's decoder), with no masks, in a browser
//   whose WebGPU offers no adapter (the CPU twins run, and the page says why): a box is
//   dragged on each image (with a finger on the reference, the mouse on the query); include and exclude
//   strokes find the masks again; bad boxes (a few pixels, past or outside the image's edge, over the whole
//   image, malformed), a wrong depth unit, a truncated mask, an iPhone HEIC photo and a WebP query without
//   its K are refused with messages that say what to fix.
// - boxes: upload's checks of boxes, strokes and refusals alone (no estimate; seconds).
// - phone: phone captures built here from the sample (captures.mjs): a 300-frame .r3d reaches its thumbnail
//   strip within OPEN_MS, lazily; broken captures are refused with the library's messages; the sample as a
//   Stray Scanner zip shows the phone's rotation (= the ground truth), and where its colour is only in a
//   video the browser cannot decode, the page says so and takes stills instead; the sample as a .r3d, frames picked
//   from the strip, boxes typed, is estimated within MAX_PHONE_ERROR_DEG of the phone's rotation; then with a
//   query photo from elsewhere without K, whose K the page approximates from its EXIF and says so.
// - load: the first load (issue 17) on a connection paced at FAST_BYTES_PER_S: the wasm is under
//   MAX_WASM_BYTES, its download shows bytes of total, the page is usable (its wasm running, the sample
//   loaded) within USABLE_MS and its main thread is never blocked for long; with the semantic maps off the
//   model is not fetched, not even by a run; turned on, the model's download shows bytes of total and a run
//   uses it; then, the server stopped and the context offline, a second visit starts from the service
//   worker's cache and runs with semantic maps; a new build (another pkg/version.js) replaces the cached one.
// - repro: reproduction: the tab's bundle of a run is reproduced by the native CLI, the CLI's bundle (from its
//   link, after the page shows the host and size) by the tab, the run's link reruns it to the identical
//   result, a link to a user's files (after the page lists each) is estimated and its run's link reruns
//   it identically, an edited bundle does not reproduce, and malformed bundles and links are refused;
// - result: a run reports progress inside its stages (candidates scored of the total, refinement steps
//   with their loss), a Cancel stops it within CANCEL_MS, and the next run gives the right rotation, drawn:
//   the estimate over the whole query with its axes, the loss curve, a thumbnail per hypothesis (a click
//   draws it over the query) and the mesh turned by a drag; the search on two workers gives the rotation
//   and loss of one;
// - live: the live mode on a fake camera playing a sequence that `refpose sequence` renders from the BOP
//   model of the sample's object along a path through real frames' GT poses (needs ../shared; skipped
//   with the reason otherwise): a frozen frame is estimated from a typed box, then tracked; the tracked
//   rotation is within MAX_TRACK_ERROR_DEG of the path's on MIN_TRACKED of the frames that show the object
//   whole until it first leaves, the frame rate and latency are reported while tracking, and the stretch
//   out of the picture is reported lost and recovered within MAX_TRACK_ERROR_DEG;
//   it lasts 12 s, so the lost track asks for a full estimate (the page freezes the frame and runs one),
//   which on a picture without the object must not be taken up (`cargo test --test track` checks one
//   that finds an object that came back turned).
// Usage: node tests/e2e/app.mjs [load|auto|kernels|nogpu|upload|boxes|phone|live|repro|result|all]   (screenshots in out/e2e/)
import { chromium } from 'playwright-core';
import { mkdir, readFile, stat, writeFile } from 'node:fs/promises';
import { join } from 'node:path';
import { serve } from '../serve.mjs';
import { broken, longR3d, queryPhoto, sampleR3d, sampleStray } from './captures.mjs';
import { execFileSync } from 'node:child_process';
import { deflateRawSync, inflateRawSync } from 'node:zlib';
import { zip } from './zip.mjs';

const CHROMIUM = process.env.CHROMIUM || '/usr/bin/chromium';
const FLAGS = ['--headless', '--no-sandbox', '--disable-quic', '--no-first-run',
  '--disable-background-networking', '--disable-component-update', '--disable-sync'];
// The rotation error on the sample, bounded from what this test measured (2026-12-15, fast configuration,
// CPU twins in the tab): 1.99 deg with its ground-truth masks, 1.70 deg (auto) and 1.74 deg (upload) with
// boxes only (with the ground-truth masks the other hypotheses the page lists were 11-31 deg off); 1.42 deg
// (auto, 2026-12-19) with the query's mask cut again with the reference's semantic prior.
const MAX_ERROR_DEG = 5;
const MAX_BOX_ERROR_DEG = 5;
// The masks found from the sample's boxes against its ground-truth masks (IoU), measured 0.994 for the
// reference (depth, refined on colour) and 0.853 for the query (GrabCut; 0.832 with the semantic prior,
// which gains over the dev pairs but not on this one); the query's bound is the issue's target for the
// median over the dev pairs.
const MIN_IOU = { reference: 0.9, query: 0.8 };
// Opening a 300-frame capture, from choosing the file to the strip's first thumbnails (the issue's bound).
const OPEN_MS = 2000;
// The estimate on the sample as a phone capture against the phone's rotation (the issue's bound).
const MAX_PHONE_ERROR_DEG = 10;
// The first load (issue 17's targets): the wasm's size, and the page usable in under 3 s on a fast
// connection, here 100 Mbit/s.
const MAX_WASM_BYTES = 8e6;
const FAST_BYTES_PER_S = 12.5e6;
const USABLE_MS = 3000;
// The longest the page's own thread may be busy at once while it loads (the wasm compiles in the worker).
const MAX_TASK_MS = 500;
const mb = (n) => (n / 1e6).toFixed(1);
// How soon a Cancel must have stopped the run and left the page ready (issue 17: a fraction of a second).
const CANCEL_MS = 500;

// The issue's bounds: the tracked rotation within 15 deg of the path's on 80% of the frames that show the
// object whole.
const MAX_TRACK_ERROR_DEG = 15;
const MIN_TRACKED = 0.8;
// How long the tracking runs before it waits for the full estimate: most of one pass of the looped
// sequence (25 s: 12 s of it out of the picture, twice the 6 s a track stays lost before it asks for a
// full estimate, however few frames a slow tab searches meanwhile).
const TRACK_MS = 20_000;
/** Longest wait, after those, for a lost track's full estimate to be answered, and then for the track. */
const FULL_SEARCH_MS = 60_000;
// How long the track is watched once it is found again: a slow machine's full estimate lets the object
// come back mid-turn, where the first frames found may be the farthest off (`refpose track
// --full-search-plays-s`: 2-20 deg, then settling; BENCHMARKS.md, "Tracking while the camera plays on").
const FOUND_AGAIN_MS = 4_000;
const LMO = new URL('../../../shared/data/lmo-scene2/lmo/', import.meta.url).pathname;

/** The sequence's frame number from the barcode `refpose sequence --barcode` wrote into its bottom rows. */
const BARCODE_HOOK = () => {
  /** The frame number in the bottom rows of an RGBA picture. */
  window.__frameNumber = ({ width, height, data }) => {
    let n = 0;
    for (let bit = 0; bit < 16; bit++) {
      const i = 4 * ((height - 4) * width + Math.floor((bit + 0.5) * (width / 16)));
      if (data[i] + data[i + 1] + data[i + 2] > 3 * 128) n |= 1 << bit;
    }
    return n;
  };
  window.__grabbed = [];
  const read = CanvasRenderingContext2D.prototype.getImageData;
  CanvasRenderingContext2D.prototype.getImageData = function (...args) {
    const img = read.apply(this, args);
    if (this.canvas.id === 'live-grab') window.__grabbed.push(window.__frameNumber(img));
    return img;
  };
};


// Each check says when it passed (seconds since the start), so a slow run shows which part took the time.
const STARTED = Date.now();
function check(ok, what) {
  if (!ok) throw new Error(`e2e: ${what}`);
  console.log(`e2e: ok: ${what} (at ${((Date.now() - STARTED) / 1000).toFixed(0)} s)`);
}

// Refusals the page showed, recorded beside the native tests' for README.md's bad-input table
// (tests/bad_inputs.mjs): called after the check that the message is right.
const REFUSALS = join(process.env.CARGO_TARGET_DIR || 'target', 'tmp', 'bad-inputs');
async function recordRefusal(input, message) {
  await mkdir(REFUSALS, { recursive: true });
  const slug = input.replace(/[^A-Za-z0-9]/g, '-');
  await writeFile(join(REFUSALS, `web-${slug}.json`), JSON.stringify({ where: 'web app', input, message: message.trim() }));
}

const SAMPLE = new URL('../../www/sample/test/000002/', import.meta.url);
const sampleFile = (p) => new URL(p, SAMPLE).pathname;

/** Fills the "own captures" form with the sample's files (K of each image from scene_camera.json); the
 * masks only where given. */
async function fillOwn(page, { unit, refMask, queryMask, queryRgb, queryK = true }) {
  const camera = JSON.parse(await readFile(sampleFile('scene_camera.json'), 'utf8'));
  if (!(await page.locator('#own').evaluate((d) => d.open))) await page.locator('#own summary').click();
  await page.setInputFiles('#ref-rgb', sampleFile('rgb/001107.png'));
  await page.setInputFiles('#ref-depth', sampleFile('depth_render/001107.png'));
  await page.setInputFiles('#ref-mask', refMask ? [refMask] : []);
  await page.fill('#ref-unit', String(unit));
  await page.setInputFiles('#q-rgb', queryRgb || sampleFile('rgb/000079.png'));
  await page.setInputFiles('#q-mask', queryMask ? [queryMask] : []);
  await page.uncheck('#q-same-k');
  for (const [prefix, im] of queryK ? [['ref', '1107'], ['q', '79']] : [['ref', '1107']]) {
    const k = camera[im].cam_K;
    for (const [n, v] of [['fx', k[0]], ['fy', k[4]], ['cx', k[2]], ['cy', k[5]]]) await page.fill(`#${prefix}-${n}`, String(v));
  }
  await page.locator('#load-own').click();
}

/** The sample's query picture encoded as WebP by the page's browser (at its best quality), written to
 * out/e2e/query.webp; its path. */
async function sampleAsWebp(page) {
  const webp = await page.evaluate(async (url) => {
    const bitmap = await createImageBitmap(await (await fetch(url)).blob());
    const canvas = new OffscreenCanvas(bitmap.width, bitmap.height);
    canvas.getContext('2d').drawImage(bitmap, 0, 0);
    const bytes = new Uint8Array(await (await canvas.convertToBlob({ type: 'image/webp', quality: 1 })).arrayBuffer());
    return Array.from(bytes);
  }, 'sample/test/000002/rgb/000079.png');
  check(webp[8] === 0x57 && webp[9] === 0x45, `[upload] the browser encodes WebP (${webp.length} bytes)`);
  await mkdir('out/e2e', { recursive: true });
  await writeFile('out/e2e/query.webp', Buffer.from(webp));
  return 'out/e2e/query.webp';
}

/** What an image's mask line says: {state: none|busy|ok|error, text, iou (sample only), pixels}. */
function maskState(page, prefix) {
  return page.locator(`#${prefix}-seg`).evaluate((e) => ({
    state: e.dataset.state, text: e.textContent, iou: Number(e.dataset.iou), pixels: Number(e.dataset.pixels),
  }));
}

/** Waits for the answer to an image's latest mask request (a mask or a message). */
async function maskDone(page, prefix) {
  await page.waitForFunction((p) => ['ok', 'error'].includes(document.getElementById(`${p}-seg`).dataset.state),
    prefix, { timeout: 60_000 });
  return maskState(page, prefix);
}

/** Drags from image pixel `a` to image pixel `b` on an image's canvas, which is scaled to the display (the
 * page maps the pointer back to image pixels): with the mouse, or with a finger (touch events, which the
 * browser turns into pointer events as on a phone; the page needs a context with hasTouch). */
async function dragOn(page, which, a, b, { steps = 8, touch = false } = {}) {
  const canvas = page.locator(`#ed-${which} canvas.top`);
  await canvas.scrollIntoViewIfNeeded();
  const r = await canvas.boundingBox();
  const [w, h] = await canvas.evaluate((c) => [c.width, c.height]);
  const at = (t) => [0, 1].map((i) => [r.x, r.y][i] + ((a[i] + t * (b[i] - a[i]) + 0.5) * [r.width, r.height][i]) / [w, h][i]);
  if (touch) {
    const cdp = await page.context().newCDPSession(page);
    const point = (t) => { const [x, y] = at(t); return { x, y }; };
    await cdp.send('Input.dispatchTouchEvent', { type: 'touchStart', touchPoints: [point(0)] });
    for (let i = 1; i <= steps; i++) await cdp.send('Input.dispatchTouchEvent', { type: 'touchMove', touchPoints: [point(i / steps)] });
    await cdp.send('Input.dispatchTouchEvent', { type: 'touchEnd', touchPoints: [] });
    await cdp.detach();
    return;
  }
  await page.mouse.move(...at(0));
  await page.mouse.down();
  await page.mouse.move(...at(1), { steps });
  await page.mouse.up();
}

/** The sample's preset boxes, as the page shows them once it has loaded the sample. */
async function presetBoxes(page) {
  await page.waitForFunction(() => !document.getElementById('run').disabled);
  const boxes = {};
  for (const p of ['ref', 'q']) boxes[p] = (await page.inputValue(`#${p}-box`)).split(',').map(Number);
  return boxes;
}

/** Keeps every stage text the page shows, as it shows them, in `window.__stages`. */
async function recordStages(page) {
  await page.addInitScript(() => {
    window.__stages = [];
    addEventListener('DOMContentLoaded', () => {
      const el = document.getElementById('stage');
      new MutationObserver(() => window.__stages.push(el.textContent)).observe(el, { childList: true, characterData: true, subtree: true });
    });
  });
}

/** Opens the app with `query`, waits for its result and returns what it shows. */
async function runPage(base, name, { gpu, query, before, after, touch = false }) {
  const browser = await chromium.launch({ executablePath: CHROMIUM, args: [...FLAGS, '--enable-unsafe-webgpu'] });
  try {
    const page = await (await browser.newContext({ hasTouch: touch })).newPage();
    // A browser without WebGPU, or with one that offers no adapter, is made so in the page itself: what
    // Chromium exposes without --enable-unsafe-webgpu changes from one version to the next.
    if (gpu === 'absent') await page.addInitScript(() => { delete Navigator.prototype.gpu; });
    if (gpu === 'no-adapter') await page.addInitScript(() => { navigator.gpu.requestAdapter = async () => null; });
    const problems = [];
    page.on('pageerror', (e) => problems.push(`page error: ${e.message}`));
    page.on('console', (m) => { if (m.type() === 'error') problems.push(`console: ${m.text()}`); });
    await recordStages(page);
    const t0 = Date.now();
    await page.goto(`${base}/?${before ? '' : 'run=1&'}${query}`);
    if (before) await before(page);
    const notice = await page.locator('#gpu').textContent();
    console.log(`e2e [${name}]: ${notice}`);
    // The page shows the worker's progress and keeps answering while it runs.
    await page.waitForFunction(() => {
      const s = document.getElementById('stage').textContent;
      return s.endsWith('…') && s !== 'starting…';
    }, null, { timeout: 60_000 });
    check(await page.locator('#progress').isVisible(), `[${name}] progress: "${await page.locator('#stage').textContent()}"`);
    const done = await Promise.race([
      page.locator('#result').waitFor({ state: 'visible', timeout: 540_000 }).then(() => 'result'),
      page.locator('#error').waitFor({ state: 'visible', timeout: 540_000 }).then(() => 'error'),
    ]);
    if (done === 'error') throw new Error(`e2e [${name}]: the page reports: ${await page.locator('#error').textContent()}`);
    const details = await page.locator('#details').textContent();
    console.log(`e2e [${name}]: ${await page.locator('#headline').textContent()} (${((Date.now() - t0) / 1000).toFixed(0)} s)`);
    console.log(`e2e [${name}]: ${details}`);
    await mkdir('out/e2e', { recursive: true });
    await page.screenshot({ path: `out/e2e/${name}.png`, fullPage: true });
    check(problems.length === 0, `[${name}] no page errors${problems.length ? `: ${problems.join('; ')}` : ''}`);
    const matrix = await page.locator('#matrix td').allTextContents();
    if (after) await after(page);
    return {
      masks: { reference: await maskState(page, 'ref'), query: await maskState(page, 'q') },
      notice,
      details,
      errorDeg: Number(await page.locator('#result').getAttribute('data-error-deg')),
      rows: matrix.map(Number),
      initRows: JSON.parse(await page.locator('#result').getAttribute('data-init-rows')),
      loss: Number(/Loss ([0-9.]+)/.exec(details)[1]),
      searchLoss: Number(/\(search ([0-9.]+)\)/.exec(details)[1]),
      stages: await page.evaluate(() => window.__stages),
    };
  } finally {
    await browser.close();
  }
}

const angleBetween = (a, b) => {
  // Rows of two rotations, row-major 9: the angle of A^T B, from |A - B| = 2 sqrt(2) sin(angle / 2). Not
  // from the trace of A^T B: the page's rows have 4 decimals, and acos near 1 turns their rounding into
  // half a degree between a matrix and itself.
  const d = Math.hypot(...a.map((v, i) => v - b[i]));
  return (2 * Math.asin(Math.min(1, d / (2 * Math.SQRT2))) * 180) / Math.PI;
};

const which = process.argv[2] || 'all';
if (which === 'load' || which === 'all') await firstLoad();
const server = await serve(0);
const base = `http://127.0.0.1:${server.address().port}`;
try {
  if (which === 'auto' || which === 'all') {
    const r = await runPage(base, 'auto', { gpu: 'on', query: 'config=fast&device=auto' });
    check(r.errorDeg < MAX_BOX_ERROR_DEG, `[auto] boxes only: error ${r.errorDeg.toFixed(2)} deg < ${MAX_BOX_ERROR_DEG}`);
    check(/on cpu \(the WebGPU adapter is a software one/.test(r.details), '[auto] the software adapter hands over to the CPU twins, and says so');
    for (const w of ['reference', 'query']) {
      const m = r.masks[w];
      check(/found from the box/.test(m.text) && m.iou >= MIN_IOU[w], `[auto] the ${w} mask is found from its box: IoU ${m.iou.toFixed(3)} >= ${MIN_IOU[w]} ("${m.text}")`);
    }
    check(/helped by the reference's semantic features/.test(r.masks.query.text), `[auto] with semantic maps on, the query's mask is cut again with the reference's semantic prior ("${r.masks.query.text}")`);
  }
  if (which === 'kernels' || which === 'all') {
    const small = encodeURIComponent(await readFile(new URL('small.json', import.meta.url), 'utf8'));
    const gpu = await runPage(base, 'kernels-gpu', { gpu: 'on', query: `config=${small}&device=gpu` });
    const cpu = await runPage(base, 'kernels-cpu', { gpu: 'on', query: `config=${small}&device=cpu` });
    check(/search on gpu/.test(gpu.details) && /search on cpu/.test(cpu.details), '[kernels] WebGPU kernels, then CPU twins');
    // The same candidates score the same, so the searches pick the same pose; refinement then follows each
    // backend's own gradients.
    const searched = angleBetween(gpu.initRows, cpu.initRows);
    check(searched < 1e-3, `[kernels] WebGPU and CPU twins search to the same rotation (${searched.toFixed(5)} deg apart)`);
    check(Math.abs(gpu.searchLoss - cpu.searchLoss) < 1e-3, `[kernels] search losses ${gpu.searchLoss} and ${cpu.searchLoss} agree`);
    const refined = angleBetween(gpu.rows, cpu.rows);
    check(refined < 1, `[kernels] refined rotations within 1 deg: ${refined.toFixed(3)} deg apart`);
    check(Math.abs(gpu.loss - cpu.loss) < 0.03 * cpu.loss, `[kernels] refined losses ${gpu.loss} and ${cpu.loss} within 3%`);
    // The GPU device lost (destroyed before the run): the CPU twins carry on, the page says why, and the
    // result is theirs.
    const lost = await runPage(base, 'kernels-lost', { gpu: 'on', query: `config=${small}&device=gpu&fault=gpu-lost` });
    check(/search on cpu \(.*the CPU twins made the estimate instead\)/.test(lost.details), `[kernels] a lost GPU device hands over to the CPU twins, and says so: "${lost.details}"`);
    // The page's CPU run shares its search and refinement with a helper worker, the fallback runs alone:
    // the same result (the workers mode checks one worker against two).
    check(angleBetween(lost.initRows, cpu.initRows) < 1e-3 && Math.abs(lost.searchLoss - cpu.searchLoss) < 1e-6,
      `[kernels] after the loss the CPU twins search to the CPU run's rotation (${angleBetween(lost.initRows, cpu.initRows).toFixed(5)} deg, loss ${lost.searchLoss} against ${cpu.searchLoss})`);
    check(angleBetween(lost.rows, cpu.rows) < 1e-3 && lost.loss === cpu.loss, `[kernels] and refine to its rotation (${angleBetween(lost.rows, cpu.rows).toFixed(5)} deg, loss ${lost.loss} against ${cpu.loss})`);
    // A device with 8 MiB for render targets: the batches shrink until they fit, the GPU carries on, the
    // page says so, and the result is the GPU run's.
    const oom = await runPage(base, 'kernels-oom', { gpu: 'on', query: `config=${small}&device=gpu&fault=gpu-oom` });
    check(/search on gpu.*\(the GPU ran out of memory for \d+ renders at once.*at a time\)/.test(oom.details), `[kernels] out of GPU memory, the batches shrink, and the page says so: "${oom.details}"`);
    // The same candidate wins (its loss within rounding: a render's place in its atlas moves its pixels by
    // rounding errors); the refinement, one render at a time, is the same.
    const same = (a, b) => JSON.stringify(a) === JSON.stringify(b);
    check(same(oom.initRows, gpu.initRows) && Math.abs(oom.searchLoss - gpu.searchLoss) <= 1e-6 * gpu.searchLoss && same(oom.rows, gpu.rows) && oom.loss === gpu.loss,
      `[kernels] in smaller batches the GPU searches and refines to its own result (loss ${oom.searchLoss} against ${gpu.searchLoss}, refined ${oom.loss} against ${gpu.loss})`);
  }
  if (which === 'nogpu' || which === 'all') {
    const r = await runPage(base, 'no-webgpu', { gpu: 'absent', query: 'config=fast&masks=gt' });
    check(/has no WebGPU/.test(r.notice), '[no-webgpu] the page says that WebGPU is missing');
    await recordRefusal('a browser without WebGPU', r.notice);
    check(['reference', 'query'].every((w) => /the sample's ground-truth mask, .* \(it wins over a box\)/.test(r.masks[w].text)), '[no-webgpu] masks=gt runs on the sample\'s ground-truth masks');
    check(/search on cpu/.test(r.details), '[no-webgpu] ran on the CPU');
    check(r.errorDeg < MAX_ERROR_DEG, `[no-webgpu] error ${r.errorDeg.toFixed(2)} deg < ${MAX_ERROR_DEG}`);
    // Given masks: the colours' pick refines its best three, one after the other, and says which.
    const refining = [1, 2, 3].map((i) => r.stages.find((s) => s.startsWith(`refining hypothesis ${i} of the best 3 by gradient steps`)));
    check(refining.every(Boolean), `[no-webgpu] the given masks' best three are refined in turn ("${refining[2]}")`);
  }
  if (which === 'upload' || which === 'all') {
    const own = await runPage(base, 'upload', {
      gpu: 'no-adapter',
      query: 'config=fast',
      touch: true,
      before: async (page) => {
        // The sample's preset boxes are the boxes a user would drag on the same files.
        const boxes = await presetBoxes(page);
        // The query as a WebP picture, which the page's decoder does not read: the browser draws it again.
        await fillOwn(page, { unit: 0.001, queryRgb: await sampleAsWebp(page) });
        await page.waitForFunction(() => document.getElementById('pair-status').textContent.includes('your captures'));
        // The reference's box is dragged with a finger, the query's with the mouse.
        for (const [p, w, touch] of [['ref', 'reference', true], ['q', 'query', false]]) {
          const before = await maskState(page, p);
          check(before.state === 'none' && /Drag a box/.test(before.text), `[upload] without a mask file the ${w} asks for a box: "${before.text}"`);
          const [x, y, bw, bh] = boxes[p];
          await dragOn(page, w, [x, y], [x + bw - 1, y + bh - 1], { touch });
          const box = await page.inputValue(`#${p}-box`);
          check(box === boxes[p].join(','), `[upload] the ${touch ? 'touch' : 'mouse'} drag on the ${w} image is the box ${box} in image pixels`);
          const m = await maskDone(page, p);
          check(m.state === 'ok' && /found from the box/.test(m.text), `[upload] ${w}: ${m.text}`);
        }
        await page.locator('#run').click();
      },
      after: async (page) => {
        // A link to these files once published names each at the folder's address + its name, so they need
        // distinct names (the sample's reference RGB and depth are both 001107.png).
        await page.fill('#files-url', `${base}/mine/`);
        await page.dispatchEvent('#files-url', 'change');
        await page.waitForFunction(() => document.getElementById('files-link-note').textContent.length > 0);
        const note = await page.locator('#files-link-note').textContent();
        check(/distinct names/.test(note) && await page.locator('#files-link').isHidden(), `[upload] a link to the run's files asks for distinct names: "${note}"`);
        // The run loaded the feature model: a box drawn again on the query is cut with the prior at once.
        const [x, y, bw, bh] = (await page.inputValue('#q-box')).split(',').map(Number);
        await dragOn(page, 'query', [x, y], [x + bw - 1, y + bh - 1]);
        const m = await maskDone(page, 'q');
        check(m.state === 'ok' && /helped by the reference's semantic features/.test(m.text), `[upload] after a run, the query's box drawn again is cut with the semantic prior: "${m.text}"`);
      },
    });
    // The files are the sample's, so its ground truth scores the result: R_q R_r^T, row-major.
    const gt = JSON.parse(await readFile(sampleFile('scene_gt.json'), 'utf8'));
    const [rr, rq] = [gt['1107'][0].cam_R_m2c, gt['79'][0].cam_R_m2c];
    const rel = [0, 1, 2].flatMap((i) => [0, 1, 2].map((j) => [0, 1, 2].reduce((acc, k) => acc + rq[3 * i + k] * rr[3 * j + k], 0)));
    const err = angleBetween(own.rows, rel);
    check(/masks [0-9.]+ s/.test(own.details), '[upload] the masks were found from the boxes');
    check(/offers no adapter/.test(own.notice) && /search on cpu/.test(own.details), `[upload] WebGPU without an adapter is named and the run is on the CPU: "${own.notice}"`);
    await recordRefusal('a browser whose WebGPU offers no adapter', own.notice);
    check(err < MAX_BOX_ERROR_DEG, `[upload] the form's captures, boxes only, the query a WebP picture, are estimated: ${err.toFixed(2)} deg from the ground truth (< ${MAX_BOX_ERROR_DEG})`);
  }
  if (which === 'upload' || which === 'boxes' || which === 'all') {
    const browser = await chromium.launch({ executablePath: CHROMIUM, args: FLAGS });
    try {
      const page = await browser.newPage();
      const problems = [];
      page.on('pageerror', (e) => problems.push(`page error: ${e.message}`));
      await page.goto(`${base}/`);
      const boxes = await presetBoxes(page);
      await fillOwn(page, { unit: 0.001 });
      await page.waitForFunction(() => document.getElementById('pair-status').textContent.includes('your captures'));
      // Bad boxes, typed into the box field or dragged (both set the box the same way), say what to fix.
      const typeBox = (p, text) => async () => {
        await page.fill(`#${p}-box`, text);
        await page.press(`#${p}-box`, 'Enter');
      };
      const badBox = async (what, set, p, pattern) => {
        await set();
        const m = await maskDone(page, p);
        check(m.state === 'error' && pattern.test(m.text), `[upload] ${what} is refused: "${m.text}"`);
        await recordRefusal(what, m.text);
      };
      await badBox('a 3x3 box', typeBox('ref', '100,100,3,3'), 'ref', /only 3x3 pixels: draw a box of at least/);
      await badBox('a box past the edge', typeBox('ref', '250,100,60,60'), 'ref', /past the 288x288 image's edge/);
      await badBox('a box outside the image', typeBox('ref', '300,10,20,20'), 'ref', /outside the 288x288 image/);
      await badBox('a box that is not x,y,w,h', typeBox('ref', '10,10,50'), 'ref', /has 3 values/);
      await badBox('a box over the whole image', () => dragOn(page, 'reference', [0, 0], [287, 287]), 'ref', /covers 100% of the 288x288 image/);
      await badBox('a 3x3 drag', () => dragOn(page, 'query', [140, 140], [142, 142]), 'q', /only 3x3 pixels/);
      await page.locator('#run').click();
      await page.locator('#error').waitFor({ state: 'visible', timeout: 60_000 });
      const msg = await page.locator('#error').textContent();
      check(/^The reference: the box 0,0,288,288 covers 100%/.test(msg), `[upload] running with a bad box says which image and what to fix: "${msg}"`);
      await recordRefusal('running with a bad box', msg);
      // Strokes find the mask again: an exclude stroke across the reference's object takes away what it
      // covers (and the part the cut leaves behind), an include stroke on the query re-runs GrabCut with it;
      // clearing the strokes gives the box's mask back.
      for (const [p, w] of [['ref', 'reference'], ['q', 'query']]) {
        const [x, y, bw, bh] = boxes[p];
        await page.check('input[name="tool"][value="box"]');
        await dragOn(page, w, [x, y], [x + bw - 1, y + bh - 1]);
        const plain = await maskDone(page, p);
        check(plain.state === 'ok', `[upload] ${w} from its box again: ${plain.text}`);
        const kind = p === 'ref' ? 'exclude' : 'include';
        await page.check(`input[name="tool"][value="${kind}"]`);
        const row = y + Math.round(bh / 2) + (p === 'ref' ? 0 : Math.round(bh / 4));
        await dragOn(page, w, [x + 3, row], [x + (p === 'ref' ? bw - 1 : Math.round(bw / 3)), row], { steps: 12 });
        const stroked = await maskDone(page, p);
        check(stroked.state === 'ok' && /and 1 stroke/.test(stroked.text) && (kind === 'include' || stroked.pixels < plain.pixels),
          `[upload] an ${kind} stroke on the ${w} finds the mask again: ${plain.pixels} -> ${stroked.pixels} pixels ("${stroked.text}")`);
        await page.screenshot({ path: `out/e2e/upload-${kind}-stroke.png`, fullPage: true });
        await page.locator(`#${p}-clear`).click();
        const cleared = await maskDone(page, p);
        check(cleared.pixels === plain.pixels, `[upload] clearing the ${w}'s strokes gives its box's mask back (${cleared.pixels} pixels)`);
      }
      check(problems.length === 0, `[upload] no page errors${problems.length ? `: ${problems.join('; ')}` : ''}`);

      const refused = async (what, options, pattern) => {
        await fillOwn(page, options);
        // Running before the form's files have loaded would run the sample instead.
        await page.waitForFunction(() => document.getElementById('pair-status').textContent.includes('your captures'));
        const t0 = Date.now();
        await page.locator('#run').click();
        await page.locator('#error').waitFor({ state: 'visible', timeout: 60_000 });
        const text = await page.locator('#error').textContent();
        check(pattern.test(text), `[upload] ${what} is refused in ${((Date.now() - t0) / 1000).toFixed(1)} s: "${text}"`);
        await recordRefusal(what, text);
      };
      const masks = { refMask: sampleFile('mask_visib/001107_000000.png'), queryMask: sampleFile('mask_visib/000079_000000.png') };
      await page.reload();
      await page.waitForFunction(() => !document.getElementById('run').disabled);
      await refused('depth in millimetres read as metres', { ...masks, unit: 1 }, /depth unit/);
      await page.reload();
      await page.waitForFunction(() => !document.getElementById('run').disabled);
      const mask = await readFile(masks.queryMask);
      await mkdir('out/e2e', { recursive: true });
      await writeFile('out/e2e/truncated-mask.png', mask.subarray(0, mask.length >> 1));
      await refused('a truncated mask', { ...masks, unit: 0.001, queryMask: 'out/e2e/truncated-mask.png' }, /query mask is not a readable image/);
      // Pictures that are neither JPEG nor PNG: an iPhone's HEIC photo, which Chromium cannot read (Safari
      // can, and the page then draws it again as PNG), and a WebP query without its K (drawn again, it lost
      // its EXIF focal length).
      const refusedOnLoad = async (what, options, pattern) => {
        await page.reload();
        await page.waitForFunction(() => !document.getElementById('run').disabled);
        await fillOwn(page, options);
        await page.locator('#error').waitFor({ state: 'visible', timeout: 60_000 });
        const text = await page.locator('#error').textContent();
        check(pattern.test(text), `[upload] ${what} is refused when loaded: "${text}"`);
        await recordRefusal(what, text);
      };
      await writeFile('out/e2e/photo.heic', Buffer.from('\0\0\0\x18ftypheic\0\0\0\0mif1heic\0\0\0\0', 'latin1'));
      await refusedOnLoad("an iPhone's HEIC photo", { ...masks, unit: 0.001, queryRgb: 'out/e2e/photo.heic' }, /not a picture this browser can read: give a JPEG or PNG .*HEIC/);
      await refusedOnLoad('a WebP query without its K', { ...masks, unit: 0.001, queryRgb: await sampleAsWebp(page), queryK: false }, /neither JPEG nor PNG.*give its K/);
    } finally {
      await browser.close();
    }
  }
  if (which === 'phone' || which === 'all') await phone(base);
  if (which === 'live' || which === 'all') await liveMode(base);
  if (which === 'repro' || which === 'all') await reproMode();
  if (which === 'result' || which === 'all') await resultMode(base);
} finally {
  server.close();
}

/** Waits for the run's result; a message instead fails the test. */
async function phoneResult(page) {
  const done = await Promise.race([
    page.locator('#result').waitFor({ state: 'visible', timeout: 540_000 }).then(() => 'result'),
    page.locator('#error').waitFor({ state: 'visible', timeout: 540_000 }).then(() => 'error'),
  ]);
  if (done === 'error') throw new Error(`e2e [phone]: the page reports: ${await page.locator('#error').textContent()}`);
}

/** Chooses a capture in the phone input and waits until it is open or refused: {state, text}. */
async function openPhone(page, name, bytes) {
  await page.locator('#phone-status').evaluate((e) => { e.dataset.state = ''; });
  await page.setInputFiles('#phone-file', { name, mimeType: 'application/octet-stream', buffer: bytes });
  await page.waitForFunction(() => ['ok', 'error'].includes(document.getElementById('phone-status').dataset.state), null, { timeout: 60_000 });
  return page.locator('#phone-status').evaluate((e) => ({ state: e.dataset.state, text: e.textContent }));
}

/** The phone's rotation the page shows for the picked frames (rows), once it has it. */
async function phoneRotation(page) {
  await page.waitForFunction(() => document.getElementById('phone-rotation').dataset.rows);
  return JSON.parse(await page.locator('#phone-rotation').getAttribute('data-rows'));
}

/** Picks frames by clicking their thumbnails, loads them into the editors and types the object's boxes;
 * `file` is the capture's file name, `name` the check's. */
async function usePhoneFrames(page, file, name, boxes) {
  await page.locator('#phone-strip .thumb[data-n="0"]').click(); // the reference: the radio's first role
  await page.locator('#phone-strip .thumb[data-n="1"]').click(); // then the query
  check(await page.inputValue('#phone-ref') === '0' && await page.inputValue('#phone-q') === '1', `[phone] ${name}: frames 0 and 1 picked from the strip`);
  await page.waitForFunction(() => !document.getElementById('load-phone').disabled);
  await page.locator('#load-phone').click();
  await page.waitForFunction((f) => document.getElementById('pair-status').textContent.includes(`frames 0 and 1 of ${f}.`), file, { timeout: 60_000 });
  for (const [p, box] of [['ref', boxes[0]], ['q', boxes[1]]]) {
    await page.fill(`#${p}-box`, box);
    await page.press(`#${p}-box`, 'Enter');
    const m = await maskDone(page, p);
    check(m.state === 'ok' && /found from the box/.test(m.text), `[phone] ${name}: the ${p === 'ref' ? 'reference' : 'query'} frame's mask from its box: ${m.text}`);
  }
}

async function phone(base) {
  const browser = await chromium.launch({ executablePath: CHROMIUM, args: FLAGS });
  try {
    const page = await browser.newPage();
    const problems = [];
    page.on('pageerror', (e) => problems.push(`page error: ${e.message}`));
    page.on('console', (m) => { if (m.type() === 'error') problems.push(`console: ${m.text()}`); });
    await page.goto(`${base}/?config=fast`);
    // The sample's masks are found first (the worker does one thing at a time).
    await presetBoxes(page);
    await maskDone(page, 'ref');
    await maskDone(page, 'q');
    await page.locator('#phone summary').click();

    // Opening a 300-frame capture: timed in the page from the file's choice to the first thumbnail shown.
    const long = longR3d(300);
    await page.locator('#phone-file').evaluate((el) => el.addEventListener('change', () => { window.phoneT0 = performance.now(); }, { once: true }));
    const t0 = Date.now();
    await page.setInputFiles('#phone-file', { name: 'long.r3d', mimeType: 'application/octet-stream', buffer: long });
    const openMs = await (await page.waitForFunction(() => {
      const shown = [...document.querySelectorAll('#phone-strip img')].some((i) => i.complete && i.naturalWidth > 0);
      return shown && performance.now() - window.phoneT0;
    }, null, { timeout: 60_000, polling: 10 })).jsonValue();
    const wallMs = Date.now() - t0;
    const summary = await page.locator('#phone-summary').textContent();
    check(/300 frames with depth/.test(summary), `[phone] the 300-frame capture's summary: "${summary}"`);
    check(openMs < OPEN_MS, `[phone] a 300-frame .r3d (${(long.length / 1e6).toFixed(1)} MB) reaches its thumbnail strip in ${openMs.toFixed(0)} ms < ${OPEN_MS} (${wallMs} ms with the test's file transfer)`);
    const [thumbs, fetched] = await page.locator('#phone-strip').evaluate((s) => [s.children.length, s.querySelectorAll('img[src]').length]);
    check(thumbs === 36 && fetched < thumbs, `[phone] the strip holds ${thumbs} evenly spaced frames and fetched only the ${fetched} in view`);
    await page.locator('#phone-strip').evaluate((s) => { s.scrollLeft = s.scrollWidth; });
    await page.waitForFunction(() => document.querySelector('#phone-strip .thumb:last-child img[src]'), null, { timeout: 10_000 });
    check(await page.locator('#phone-strip .thumb:last-child').getAttribute('data-n') === '299', '[phone] scrolling the strip fetches the last frame\'s thumbnail');
    await mkdir('out/e2e', { recursive: true });
    await page.screenshot({ path: 'out/e2e/phone-strip.png', fullPage: true });

    for (const b of broken(long)) {
      const s = await openPhone(page, b.name, b.bytes);
      check(s.state === 'error' && b.pattern.test(s.text), `[phone] ${b.name} is refused: "${s.text}"`);
      await recordRefusal(`a phone capture: ${b.what}`, s.text);
    }

    // The sample as a Stray Scanner zip with exported frames: the phone's rotation is the ground truth, and
    // the frames' depth (16-bit millimetres at 256x192) segments.
    const stray = sampleStray();
    const opened = await openPhone(page, 'stray.zip', stray.bytes);
    check(opened.state === 'ok' && /a Stray Scanner capture, 2 frames/.test(await page.locator('#phone-summary').textContent()), `[phone] the Stray zip opens: "${opened.text}"`);
    await usePhoneFrames(page, 'stray.zip', 'Stray', stray.boxes);
    const strayRows = await phoneRotation(page);
    const strayOff = angleBetween(strayRows.flat(), stray.rotation.flat());
    check(strayOff < 0.05, `[phone] Stray: the phone's rotation is the ground truth (${strayOff.toFixed(4)} deg apart)`);

    // Its colour only in an rgb.mp4 this browser cannot decode: the page says so and takes still pictures.
    const video = sampleStray({ exported: false });
    check((await openPhone(page, 'stray-video.zip', video.bytes)).state === 'ok', '[phone] a Stray zip without exported frames opens');
    await page.waitForFunction(() => !document.getElementById('load-phone').disabled);
    await page.locator('#load-phone').click();
    await page.waitForFunction(() => document.getElementById('phone-status').dataset.state === 'error', null, { timeout: 60_000 });
    const refusal = await page.locator('#phone-status').textContent();
    check(/cannot decode the capture's rgb\.mp4 .*HEVC.*Choose a picture of the frame below/.test(refusal) && await page.locator('#phone-stills').isVisible(),
      `[phone] an undecodable rgb.mp4 is named and stills are asked for: "${refusal}"`);
    // The browser's own words (its demuxer's error) change with its version; the table shows them as REASON.
    await recordRefusal('a Stray capture whose colour is only in an rgb.mp4 the browser cannot decode',
      refusal.replace(/rgb\.mp4 \(.*?\): Stray/, 'rgb.mp4 (REASON): Stray'));
    await page.setInputFiles('#phone-ref-still', { name: '000000.png', mimeType: 'image/png', buffer: video.pictures[0] });
    await page.setInputFiles('#phone-q-still', { name: '000001.png', mimeType: 'image/png', buffer: video.pictures[1] });
    await usePhoneFrames(page, 'stray-video.zip', 'Stray with stills', video.boxes);

    // The sample as a .r3d: estimated from boxes, checked against the phone's rotation.
    const r3d = sampleR3d();
    check((await openPhone(page, 'sample.r3d', r3d.bytes)).state === 'ok', '[phone] the sample .r3d opens');
    await usePhoneFrames(page, 'sample.r3d', 'r3d', r3d.boxes);
    const rows = await phoneRotation(page);
    const off = angleBetween(rows.flat(), r3d.rotation.flat());
    check(off < 0.05, `[phone] r3d: the phone's rotation is the ground truth (${off.toFixed(4)} deg apart): "${await page.locator('#phone-rotation').textContent()}"`);
    await page.locator('#run').click();
    await phoneResult(page);
    const headline = await page.locator('#headline').textContent();
    const checkLine = await page.locator('#check').textContent();
    console.log(`e2e [phone]: ${headline}`);
    console.log(`e2e [phone]: ${await page.locator('#details').textContent()}`);
    await page.screenshot({ path: 'out/e2e/phone.png', fullPage: true });
    const err = Number(await page.locator('#result').getAttribute('data-error-deg'));
    check(/from the phone's own rotation \(the built-in check for a static object\)/.test(headline) && /a [0-9.]+° turn; the estimate is [0-9.]+° from it/.test(checkLine),
      `[phone] the result shows the phone's rotation and the estimate's angle to it: "${checkLine}"`);
    check(err < MAX_PHONE_ERROR_DEG, `[phone] the estimate is ${err.toFixed(2)} deg from the phone's rotation (< ${MAX_PHONE_ERROR_DEG})`);

    // The query as a photo from elsewhere with no K typed in: the K comes from its EXIF, labelled approximate.
    const photo = queryPhoto();
    await page.setInputFiles('#phone-q-rgb', { name: 'query.png', mimeType: 'image/png', buffer: photo.bytes });
    await page.waitForFunction(() => !document.getElementById('load-phone').disabled);
    await page.locator('#load-phone').click();
    await page.waitForFunction(() => document.getElementById('pair-status').textContent.includes('a picture from elsewhere'), null, { timeout: 60_000 });
    await page.fill('#q-box', r3d.boxes[1]);
    await page.press('#q-box', 'Enter');
    const m = await maskDone(page, 'q');
    const how = `approximate K: EXIF 35 mm equivalent focal length ${photo.mm} mm`;
    check(m.state === 'ok' && m.text.includes(how), `[phone] a query photo without K gets one from its EXIF: "${m.text}"`);
    await page.fill('#ref-box', r3d.boxes[0]);
    await page.press('#ref-box', 'Enter');
    await maskDone(page, 'ref');
    await page.locator('#run').click();
    await phoneResult(page);
    const note = await page.locator('#k-note').textContent();
    const photoErr = angleBetween((await page.locator('#matrix td').allTextContents()).map(Number), r3d.rotation.flat());
    console.log(`e2e [phone]: with the photo's approximate K: ${await page.locator('#headline').textContent()}, ${photoErr.toFixed(2)} deg from the ground truth`);
    check(await page.locator('#k-note').isVisible() && note.includes(how), `[phone] the result says the query's K is approximate: "${note}"`);
    check(await page.locator('#check').isHidden(), '[phone] a query from elsewhere has no phone rotation to check against');
    check(problems.length === 0, `[phone] no page errors${problems.length ? `: ${problems.join('; ')}` : ''}`);
  } finally {
    await browser.close();
  }
}

/** What the page shows of its downloads and when it became usable (ms since its navigation began). */
function loadState(page) {
  return page.locator('#downloads').evaluate((d) => {
    const row = (id) => ({ ...document.getElementById(id).dataset, text: document.getElementById(id).textContent.replace(/\s+/g, ' ').trim() });
    return { ...Object.fromEntries(Object.entries(d.dataset).map(([k, v]) => [k, Number(v)])), wasm: row('dl-wasm'), model: row('dl-model'), longestTask: window.longestTask || 0 };
  });
}

/** Waits for a run's result (a message instead fails the test). */
async function result(page, name) {
  const done = await Promise.race([
    page.locator('#result').waitFor({ state: 'visible', timeout: 300_000 }).then(() => 'result'),
    page.locator('#error').waitFor({ state: 'visible', timeout: 300_000 }).then(() => 'error'),
  ]);
  if (done === 'error') throw new Error(`e2e [${name}]: the page reports: ${await page.locator('#error').textContent()}`);
  return page.locator('#details').textContent();
}

/** The names of the cache entries the service worker holds, by cache. */
function cached(page) {
  return page.evaluate(async () => {
    const out = {};
    for (const k of await caches.keys()) out[k] = (await (await caches.open(k)).keys()).map((r) => new URL(r.url).pathname);
    return out;
  });
}

/** Polls the service worker's caches until `ok` holds of them (60 s at most) and returns them. */
async function until(page, ok, what) {
  for (const t0 = Date.now(); Date.now() - t0 < 60_000; await page.waitForTimeout(200)) {
    const c = await cached(page);
    if (ok(c)) return c;
  }
  throw new Error(`e2e [load]: waited 60 s for this: ${what}; the caches: ${JSON.stringify(await cached(page))}`);
}

async function firstLoad() {
  const wasmFile = new URL('../../www/pkg/refpose_bg.wasm', import.meta.url);
  const wasmBytes = (await stat(wasmFile)).size;
  check(wasmBytes < MAX_WASM_BYTES, `[load] the wasm is ${wasmBytes} bytes (${mb(wasmBytes)} MB) < ${MAX_WASM_BYTES / 1e6} MB`);
  const small = encodeURIComponent(await readFile(new URL('small.json', import.meta.url), 'utf8'));
  let server = await serve(0, { bytesPerSecond: FAST_BYTES_PER_S });
  const port = server.address().port;
  const base = `http://127.0.0.1:${port}`;
  const stop = () => new Promise((ok) => { server.closeAllConnections(); server.close(ok); });
  const browser = await chromium.launch({ executablePath: CHROMIUM, args: [...FLAGS, '--enable-unsafe-webgpu'] });
  try {
    const context = await browser.newContext();
    // The longest task on the page's thread while it loads (a frozen page is one long task).
    await context.addInitScript(() => {
      window.longestTask = 0;
      new PerformanceObserver((list) => {
        for (const e of list.getEntries()) window.longestTask = Math.max(window.longestTask, e.duration);
      }).observe({ type: 'longtask', buffered: true });
    });
    const problems = [];
    const open = async (query, name, { allow = () => false } = {}) => {
      const page = await context.newPage();
      page.on('pageerror', (e) => problems.push(`[${name}] page error: ${e.message}`));
      page.on('console', (m) => {
        if (m.type() !== 'error') return;
        if (allow(m.text())) console.log(`e2e [load]: ${name}: the console says, as expected: ${m.text()}`);
        else problems.push(`[${name}] console: ${m.text()}`);
      });
      await page.goto(`${base}/?${query}`);
      await page.waitForFunction(() => document.getElementById('downloads').dataset.usableMs, null, { timeout: 60_000 });
      return page;
    };

    // The first visit, with the semantic maps off: a whole run, and the model is never asked for.
    const first = await open(`semantic=0&run=1&config=${small}&device=cpu`, 'first visit');
    const load = await loadState(first);
    console.log(`e2e [load]: first visit at ${mb(FAST_BYTES_PER_S * 8)} Mbit/s: service worker in control ${load.swMs} ms, ` +
      `wasm running ${load.readyMs} ms, usable ${load.usableMs} ms; longest task on the page's thread ${load.longestTask} ms; "${load.wasm.text}"`);
    check(/^[0-9.]+ of [0-9.]+ MB$/.test(load.wasm.partial) && Number(load.wasm.updates) >= 2,
      `[load] the wasm's download showed bytes of total (first "${load.wasm.partial}", ${load.wasm.updates} updates)`);
    check(load.wasm.text.includes(`${mb(wasmBytes)} MB in`), `[load] the page names the wasm's size: "${load.wasm.text}"`);
    check(load.usableMs < USABLE_MS, `[load] usable after ${load.usableMs} ms < ${USABLE_MS} on a ${mb(FAST_BYTES_PER_S * 8)} Mbit/s connection`);
    check(load.longestTask < MAX_TASK_MS, `[load] the page's thread was never busy for long: longest task ${load.longestTask} ms < ${MAX_TASK_MS}`);
    await result(first, 'load');
    check(await first.locator('#dl-model').isHidden() && !server.requests.some((p) => p.startsWith('/models/')),
      `[load] with the semantic maps off the model is not fetched, not even by a run (${server.requests.length} requests)`);

    // Turned on, the model downloads with its progress, and the next run has semantic maps.
    await first.check('#semantic');
    await first.waitForFunction(() => document.getElementById('dl-model').dataset.state === 'done', null, { timeout: 60_000 });
    const model = (await loadState(first)).model;
    check(/^[0-9.]+ of [0-9.]+ MB$/.test(model.partial) && Number(model.updates) >= 2,
      `[load] turned on, the model's download showed bytes of total (first "${model.partial}", ${model.updates} updates): "${model.text}"`);
    await first.locator('#run').click();
    await result(first, 'load');
    check(await first.locator('#c-q-sem').isVisible(), '[load] the run after has semantic maps');
    check(server.requests.filter((p) => p.startsWith('/models/')).length === 1, '[load] the model was fetched once');
    // The service worker keeps both big files as they pass (it may still be writing them).
    const kept = await until(first, (c) => Object.values(c).flat().some((p) => p.endsWith('refpose_bg.wasm')) &&
      Object.values(c).flat().some((p) => p.endsWith('.onnx')), 'the wasm and the model are cached');
    console.log(`e2e [load]: caches: ${Object.entries(kept).map(([k, v]) => `${k} (${v.length} files)`).join(', ')}`);

    // The second visit offline: no server, no network; the page starts and runs from the cache.
    await stop();
    await context.setOffline(true);
    const seen = server.requests.length;
    // Offline the browser cannot look for a newer service worker, and says so in the console.
    const offline = await open(`run=1&config=${small}&device=cpu`, 'offline', { allow: (t) => /ServiceWorker|service worker/i.test(t) });
    const again = await loadState(offline);
    const details = await result(offline, 'offline');
    check(await offline.locator('#c-q-sem').isVisible() && /search on cpu/.test(details),
      `[load] offline, a second visit is usable after ${again.usableMs} ms (wasm running ${again.readyMs} ms) and runs with semantic maps`);
    check(server.requests.length === seen, '[load] offline, nothing reached the server');
    await offline.screenshot({ path: 'out/e2e/offline.png', fullPage: true });

    // A new build: another pkg/version.js. Its service worker takes over and the old build's cache goes.
    const version = await readFile(new URL('../../www/pkg/version.js', import.meta.url), 'utf8');
    const old = /build: '([0-9a-f]+)'/.exec(version)[1];
    const next = [...old].reverse().join('') === old ? `${old}0` : [...old].reverse().join('');
    server = await serve(port, { files: { '/pkg/version.js': version.replace(old, next) } });
    await context.setOffline(false);
    const updated = await open('semantic=0', 'new build');
    // The browser looks for a new service worker once the page has loaded.
    const after = await until(updated, (c) => c[`refpose-app-${next}`] && !c[`refpose-app-${old}`], 'the old build\'s cache is replaced');
    check(after[`refpose-app-${next}`].includes('/pkg/refpose_bg.wasm') && Object.keys(after).some((k) => k.startsWith('refpose-model-')),
      `[load] a new build's service worker replaces the old build's cache (with the new wasm) and keeps the model's: ${Object.keys(after).join(', ')}`);
    check(problems.length === 0, `[load] no page errors${problems.length ? `: ${problems.join('; ')}` : ''}`);
  } finally {
    await browser.close();
    server.close();
  }
}

/** The native CLI the tests built: the release build where there is one, else the dev build. */
async function refposeBin() {
  const target = process.env.CARGO_TARGET_DIR || 'target';
  return (await stat(join(target, 'release/refpose')).catch(() => null)) ? join(target, 'release/refpose') : join(target, 'debug/refpose');
}

// ---- Live mode ----------------------------------------------------------------------------------------

async function liveMode(base) {
  const model = join(LMO, 'models/obj_000005.ply');
  if (!(await stat(model).catch(() => null))) {
    console.log(`e2e [live]: skipped: ${model} is not here (../shared holds the BOP model the sequence is rendered from)`);
    return;
  }
  const bin = await refposeBin();
  await mkdir('out/e2e', { recursive: true });
  const [video, truthPath] = ['out/e2e/live.y4m', 'out/e2e/live-truth.json'];
  execFileSync(bin, ['sequence', '--bop', LMO, '--obj', '5', '--ref', '1107', '--keys', '79,3,156,17', '--background', '79',
    '--away', '12', '--barcode', '--out', video, '--truth', truthPath], { stdio: 'inherit' });
  const truth = JSON.parse(await readFile(truthPath, 'utf8'));
  const browser = await chromium.launch({
    executablePath: CHROMIUM,
    args: [...FLAGS, '--use-fake-device-for-media-stream', '--use-fake-ui-for-media-stream', `--use-file-for-fake-video-capture=${join(process.cwd(), video)}`],
  });
  try {
    const page = await browser.newPage();
    const problems = [];
    page.on('pageerror', (e) => problems.push(`page error: ${e.message}`));
    await page.addInitScript(BARCODE_HOOK);
    await page.goto(`${base}/`);
    await page.waitForFunction(() => !document.getElementById('run').disabled, null, { timeout: 120_000 });
    await page.locator('#live-start').click();
    await page.waitForFunction(() => /640x480/.test(document.getElementById('live-source').textContent), null, { timeout: 30_000 });
    const guessed = await page.locator('#live-k-note').textContent();
    check(/approximate/.test(guessed), `[live] the camera's K is guessed and labelled: "${guessed}"`);
    const k = truth.k;
    for (const [n, v] of [['fx', k.fx], ['fy', k.fy], ['cx', k.cx], ['cy', k.cy]]) await page.fill(`#live-${n}`, String(v));
    await page.dispatchEvent('#live-fx', 'input');
    // Freeze a frame of the path's first stretch, where the object holds still, and draw its box.
    await page.locator('#live-freeze').click();
    await page.waitForFunction(() => document.getElementById('pair-status').textContent.includes('frozen frame'), null, { timeout: 30_000 });
    const frozen = await page.evaluate(() => window.__grabbed.at(-1));
    const [x, y, w, h] = truth.frames[frozen].bbox;
    await page.fill('#q-box', `${x},${y},${w},${h}`);
    await page.press('#q-box', 'Enter');
    check((await maskDone(page, 'q')).state === 'ok', `[live] the frozen frame (${frozen}) is cut from its box`);
    await page.locator('#run').click();
    await page.locator('#result').waitFor({ state: 'visible', timeout: 300_000 });
    await page.waitForFunction(() => !document.getElementById('live-track').disabled, null, { timeout: 10_000 });
    // A user holds the object still until the estimate is done; the looped sequence is still only in its
    // first 3 s, so tracking starts when the camera is back there (the frame read from its barcode).
    await page.waitForFunction(() => {
      const v = document.getElementById('live-video');
      const c = document.createElement('canvas');
      [c.width, c.height] = [v.videoWidth, v.videoHeight];
      const ctx = c.getContext('2d');
      ctx.drawImage(v, 0, 0);
      return window.__frameNumber(ctx.getImageData(0, 0, c.width, c.height)) <= 5;
    }, null, { timeout: 30_000, polling: 20 });
    await page.locator('#live-track').click();
    // The rate and latency a user reads while the object is tracked (at the end a full estimate may be
    // running, whose status says so instead).
    const reported = await page.waitForFunction(() => {
      const s = document.getElementById('live-status');
      return s.dataset.state === 'tracking' && Number(s.dataset.rate) > 0 && /tracked frames\/s · latency/.test(s.textContent) && s.textContent;
    }, null, { timeout: TRACK_MS, polling: 100 }).then((h) => h.jsonValue(), () => null);
    // Once the object has left, the status says how long until the full estimate over every rotation.
    const tracking = Date.now();
    const countdown = await page.waitForFunction(() => {
      const s = document.getElementById('live-status');
      return s.dataset.state === 'lost' && /a full estimate in \d+ s/.test(s.textContent) && s.textContent;
    }, null, { timeout: TRACK_MS, polling: 100 }).then((h) => h.jsonValue(), () => null);
    check(countdown, `[live] a lost track's status counts down to its full estimate: "${countdown}"`);
    await page.waitForTimeout(Math.max(0, TRACK_MS - (Date.now() - tracking)));
    // Away for long, the track asks for a full estimate (a run), then searches on until the object is back.
    const answered = await page.waitForFunction(() => Number(document.getElementById('live-status').dataset.fullSearches || 0) > 0, null, { timeout: FULL_SEARCH_MS })
      .then(() => true, () => false);
    check(answered, `[live] a full estimate is asked for and answered within ${FULL_SEARCH_MS / 1000} s (status: "${await page.locator('#live-status').textContent()}"; ` +
      `run: "${await page.locator('#stage').textContent()}"; error: "${await page.locator('#error').textContent().catch(() => '')}")`);
    await page.waitForFunction(() => document.getElementById('live-status').dataset.state === 'tracking', null, { timeout: FULL_SEARCH_MS }).catch(() => null);
    await page.waitForTimeout(FOUND_AGAIN_MS);
    await page.locator('#live-stop').click();
    const status = await page.locator('#live-status').evaluate((e) => ({ ...e.dataset, text: e.textContent }));
    const lines = await page.evaluate(async () => (await (await fetch(document.getElementById('live-download').href)).text())
      .trim().split('\n').map((l) => JSON.parse(l)));
    const grabbed = await page.evaluate(() => window.__grabbed);
    await page.screenshot({ path: 'out/e2e/live.png', fullPage: true });
    const rowsOf = (m) => m.flat();
    const scored = lines.map((l) => {
      const n = grabbed[l.grab - 1];
      const f = truth.frames[n];
      return { n, state: l.state, full: l.full_search, inside: f.inside, error: angleBetween(rowsOf(l.rotation), rowsOf(f.relative_rotation)) };
    });
    await writeFile('out/e2e/live-scored.json', JSON.stringify(scored));
    const whole = scored.filter((s) => s.inside >= 0.999);
    const errors = whole.map((s) => s.error).sort((a, b) => a - b);
    // Bounded over the frames tracked from the tab's own estimate until the object first leaves: after
    // it returns, where along its path the track takes it up again depends on how long the full
    // estimate ran (the camera plays on meanwhile), that is on the machine's speed. `refpose track
    // --full-search-plays-s` measures the tracking after a return at every such delay, natively
    // (BENCHMARKS.md, "Tracking after a return, at every delay").
    const firstAway = scored.findIndex((s) => s.inside === 0);
    const fromEstimate = scored.slice(0, firstAway < 0 ? scored.length : firstAway).filter((s) => s.inside >= 0.999);
    const within = fromEstimate.filter((s) => s.error <= MAX_TRACK_ERROR_DEG).length;
    const rate = Number(status.rate);
    const seconds = lines.at(-1).time_s;
    console.log(`e2e [live]: ${lines.length} frames tracked in ${seconds.toFixed(1)} s, a full estimate's included (${(lines.length / seconds).toFixed(1)} per second; the page said ${rate} over its last 2 s); ` +
      `median error on the frames showing the object whole ${errors[errors.length >> 1].toFixed(2)} deg; "${status.text}"`);
    check(scored.some((s) => s.state === 'tracking'), `[live] tracking starts (${scored.filter((s) => s.state === 'tracking').length} of ${scored.length} frames tracking)`);
    check(reported !== null, `[live] the frame rate and the latency are reported while tracking: "${reported}"`);
    check(fromEstimate.length > 0 && within >= MIN_TRACKED * fromEstimate.length,
      `[live] within ${MAX_TRACK_ERROR_DEG} deg of the path on ${within} of the ${fromEstimate.length} frames showing the object whole before it first left (>= ${MIN_TRACKED * 100}%; ` +
      `${whole.filter((s) => s.error <= MAX_TRACK_ERROR_DEG).length} of ${whole.length} over the whole run)`);
    const away = scored.filter((s) => s.inside === 0);
    check(away.length > 0 && away.every((s) => s.state === 'lost'), `[live] the ${away.length} frames with the object out of the picture are reported lost`);
    const lastAway = scored.findLastIndex((s) => s.inside === 0);
    const recovered = scored.slice(firstAway).find((s) => s.inside >= 0.999 && s.state === 'tracking' && s.error <= MAX_TRACK_ERROR_DEG);
    check(Boolean(recovered), `[live] after the object left the picture (grab ${firstAway}), tracking recovers when it returns (frame ${recovered ? recovered.n : 'none'}; last away grab ${lastAway})`);
    const full = scored.filter((s) => s.full);
    check(full.length > 0 && full.every((s) => s.state === 'lost' || (s.inside >= 0.999 && s.error <= MAX_TRACK_ERROR_DEG)),
      `[live] a full estimate's pose is taken up only where it is right (a picture without the object stays lost): ` +
      JSON.stringify(full.map((s) => ({ frame: s.n, inside: s.inside, state: s.state, error: Number(s.error.toFixed(2)) }))));
    check(problems.length === 0, `[live] no page errors${problems.length ? `: ${problems.join('; ')}` : ''}`);
  } finally {
    await browser.close();
  }
}

// ---- Reproduction -------------------------------------------------------------------------------------

/** The entries of a ZIP whose local headers hold the sizes (as the refpose library writes them). */
function unzip(bytes) {
  const entries = [];
  for (let at = 0; bytes.readUInt32LE(at) === 0x04034b50;) {
    const [method, size, nameLength, extraLength] = [bytes.readUInt16LE(at + 8), bytes.readUInt32LE(at + 18), bytes.readUInt16LE(at + 26), bytes.readUInt16LE(at + 28)];
    const name = bytes.subarray(at + 30, at + 30 + nameLength).toString('utf8');
    const start = at + 30 + nameLength + extraLength;
    const packed = bytes.subarray(start, start + size);
    entries.push({ name, data: method === 8 ? inflateRawSync(packed) : Buffer.from(packed) });
    at = start + size;
  }
  return entries;
}

/** A bundle with its recorded loss raised by a quarter, repacked. */
function tampered(bundle) {
  return zip(unzip(bundle).map((e) => {
    if (e.name !== 'refpose-bundle.json') return { ...e, deflate: true };
    const manifest = JSON.parse(e.data.toString('utf8'));
    manifest.result.loss *= 1.25;
    return { name: e.name, data: Buffer.from(JSON.stringify(manifest)), deflate: true };
  }));
}

/** A link's hash of a state's JSON, written as a stranger's tool would. */
function hashOf(json) {
  return `r1.${deflateRawSync(Buffer.from(json)).toString('base64url')}`;
}

/** Waits for a reproduction's verdict (or a message instead) and returns it. */
async function verdict(page, name) {
  const done = await Promise.race([
    page.waitForFunction(() => ['match', 'mismatch'].includes(document.getElementById('repro-result').dataset.state) &&
      !document.getElementById('result').hidden, null, { timeout: 300_000 }).then(() => 'verdict'),
    page.locator('#error').waitFor({ state: 'visible', timeout: 300_000 }).then(() => 'error'),
  ]);
  if (done === 'error') throw new Error(`e2e [repro] ${name}: the page reports: ${await page.locator('#error').textContent()}`);
  const panel = page.locator('#repro-result');
  return { state: await panel.getAttribute('data-state'), text: await page.locator('#repro-verdict').textContent() };
}

/** Opens `url` and returns what the link line says once it says something other than work under way. */
async function linkLine(page, url) {
  await page.goto('about:blank'); // a new document, not a hash change in the last one
  await page.goto(url);
  await page.waitForFunction(() => {
    const el = document.getElementById('link-status');
    return !el.hidden && !['busy', 'sample', ''].includes(el.dataset.state);
  }, null, { timeout: 120_000 });
  return page.locator('#link-status').evaluate((e) => ({ state: e.dataset.state, text: e.textContent }));
}

/** A files link's state for the sample's pictures on this test's server (each address marked
 * `from=link`), with the page's boxes and the K of each image. */
async function sampleFilesState(base, boxes) {
  const camera = JSON.parse(await readFile(sampleFile('scene_camera.json'), 'utf8'));
  const file = async (p) => ({ url: `${base}/sample/test/000002/${p}?from=link`, bytes: (await stat(sampleFile(p))).size });
  const k = (im) => { const c = camera[im].cam_K; return [c[0], c[4], c[2], c[5]]; };
  return {
    device: 'auto',
    inputs: {
      kind: 'files', config: 'fast', semantic: true,
      reference: {
        rgb: await file('rgb/001107.png'), depth: await file('depth_render/001107.png'), unit: camera['1107'].depth_scale / 1000,
        k: k('1107'), object: { kind: 'box', rect: boxes.ref },
      },
      query: { rgb: await file('rgb/000079.png'), k: k('79'), object: { kind: 'box', rect: boxes.q } },
    },
    expect: null,
  };
}

/** A files link's state with its reference's fields changed (`depth`: the depth file's). */
function withReference(s, { depth = {}, ...fields }) {
  const reference = { ...s.inputs.reference, ...fields, depth: { ...s.inputs.reference.depth, ...depth } };
  return { ...s, inputs: { ...s.inputs, reference } };
}

async function reproMode() {
  const bin = await refposeBin();
  await mkdir('out/e2e', { recursive: true });
  // The CLI's bundle of the sample (boxes only, fast configuration, semantic maps on), published by this
  // test's server, with the CLI's link to it; beside it the same bundle with its result edited.
  execFileSync(bin, ['estimate', '--bop', 'www/sample', '--obj', '5', '--ref', '1107', '--query', '79', '--depth-dir', 'depth_render',
    '--protocol', 'product', '--masks', 'box', '--config', 'fast', '--bundle-out', 'out/e2e/cli.refpose.zip'], { stdio: 'inherit' });
  const cli = await readFile('out/e2e/cli.refpose.zip');
  const server = await serve(0, { files: { '/bundles/cli.refpose.zip': cli } });
  const base = `http://127.0.0.1:${server.address().port}`;
  const link = execFileSync(bin, ['link', 'out/e2e/cli.refpose.zip', '--url', `${base}/bundles/cli.refpose.zip`, '--page', `${base}/`]).toString().trim();
  await writeFile('out/e2e/tampered.refpose.zip', tampered(cli));
  const browser = await chromium.launch({ executablePath: CHROMIUM, args: [...FLAGS, '--enable-unsafe-webgpu'] });
  try {
    const page = await browser.newPage();
    const problems = [];
    page.on('pageerror', (e) => problems.push(`page error: ${e.message}`));
    await page.addInitScript(() => { window.__injected = 0; });

    // A run in the tab: its bundle downloaded and rerun by the native CLI, and its link.
    await page.goto(`${base}/?run=1`);
    await page.locator('#result').waitFor({ state: 'visible', timeout: 300_000 });
    const [download] = await Promise.all([page.waitForEvent('download'), page.locator('#bundle-download').click()]);
    const tabBundle = 'out/e2e/tab.refpose.zip';
    await download.saveAs(tabBundle);
    check(/\.refpose\.zip$/.test(download.suggestedFilename()), `[repro] the tab's bundle downloads (${download.suggestedFilename()}, ${(await stat(tabBundle)).size} bytes)`);
    const native = execFileSync(bin, ['reproduce', tabBundle, '--device', 'cpu']).toString();
    console.log(native.trim());
    check(/\nreproduced\n?$/.test(native), '[repro] the native CLI reproduces the bundle the tab wrote');
    const boxes = await presetBoxes(page);
    const sampleLink = await page.locator('#permalink').getAttribute('href');
    check(await page.locator('#permalink').isVisible() && /^\/#r1\./.test(sampleLink), `[repro] the run's link is offered (${sampleLink.length} characters)`);
    await page.fill('#bundle-url', 'http://elsewhere.example/run.refpose.zip');
    await page.dispatchEvent('#bundle-url', 'change');
    await page.waitForFunction(() => document.getElementById('bundle-link-note').textContent.includes('https'));
    check(await page.locator('#bundle-link').isHidden(), '[repro] a bundle published over plain http elsewhere gets no link');

    // The run's link reruns the sample and finds the stated result.
    await page.goto(`${base}${sampleLink}`);
    const rerun = await verdict(page, 'the sample link');
    check(rerun.state === 'match' && /identical/.test(rerun.text), `[repro] the sample's link reruns to the identical result: "${rerun.text}"`);

    // The CLI's link: the host and size are shown and nothing is fetched before the user agrees.
    const asked = await linkLine(page, link);
    const consent = await page.locator('#link-consent-text').textContent();
    check(asked.state === 'consent' && consent.includes(`127.0.0.1:${server.address().port}`) && /MB\)/.test(consent) &&
      !server.requests.includes('/bundles/cli.refpose.zip'), `[repro] a bundle link shows its host and size first: "${consent}"`);
    await page.locator('#link-consent-no').click();
    check(!server.requests.includes('/bundles/cli.refpose.zip'), '[repro] declined, nothing is fetched');
    await page.reload();
    await page.locator('#link-consent-yes').click({ timeout: 60_000 });
    const cliRerun = await verdict(page, 'the CLI bundle');
    check(cliRerun.state === 'match', `[repro] the tab reproduces the bundle the CLI wrote: "${cliRerun.text}"`);

    // A link to a user's own files (here the sample's pictures, where this server serves them, with boxes
    // and the K of each): every file's address and size are shown and nothing is fetched before the user
    // agrees; the rerun offers its own link, with its result, which reruns to the identical result.
    const filesState = await sampleFilesState(base, boxes);
    const filesAsked = await linkLine(page, `${base}/#${hashOf(JSON.stringify(filesState))}`);
    const listed = await page.locator('#link-consent-files li').allTextContents();
    check(filesAsked.state === 'consent' && listed.length === 3 && listed.every((l) => /from=link.*MB\)$/.test(l)) &&
      !server.requests.some((r) => r.includes('from=link')), `[repro] a files link lists each file's address and size first: ${listed.join('; ')}`);
    await page.locator('#link-consent-yes').click();
    await page.locator('#result').waitFor({ state: 'visible', timeout: 300_000 });
    const filesLink = await page.locator('#permalink').getAttribute('href');
    check(await page.locator('#permalink').isVisible() && server.requests.filter((r) => r.includes('from=link')).length === 3,
      `[repro] the files are fetched once agreed, estimated, and the run's link offered (${filesLink.length} characters)`);
    await linkLine(page, `${base}${filesLink}`);
    await page.locator('#link-consent-yes').click();
    const filesRerun = await verdict(page, 'the files link');
    check(filesRerun.state === 'match' && /identical/.test(filesRerun.text), `[repro] the files link reruns to the identical result: "${filesRerun.text}"`);

    // An edited result does not reproduce.
    await page.setInputFiles('#bundle-file', 'out/e2e/tampered.refpose.zip');
    await page.locator('#result').waitFor({ state: 'hidden', timeout: 60_000 }); // the rerun has started
    const edited = await verdict(page, 'the edited bundle');
    check(edited.state === 'mismatch' && /Does not reproduce/.test(edited.text), `[repro] a bundle with an edited result does not reproduce: "${edited.text}"`);

    // Malformed bundles and links are refused with what is wrong; nothing from them becomes HTML.
    await page.setInputFiles('#bundle-file', { name: 'cut.refpose.zip', mimeType: 'application/zip', buffer: cli.subarray(0, cli.length >> 1) });
    await page.locator('#error').waitFor({ state: 'visible', timeout: 60_000 });
    const cut = await page.locator('#error').textContent();
    check(/not a readable ZIP/.test(cut), `[repro] a bundle cut short is refused: "${cut}"`);
    await recordRefusal('a reproduction bundle cut short', cut);
    const hash = sampleLink.split('#')[1];
    const sampleState = (extra) => `{"device":"auto","inputs":{"kind":"sample","config":"fast","semantic":true,"masks":{"kind":"gt"}},"expect":null${extra}}`;
    const bad = [
      ['a link cut short', `#${hash.slice(0, hash.length >> 1)}`, /cut short/],
      ['a link of a later version', '#r2.AAAA', /version 2 link/],
      ['a link longer than 16 KiB', `#r1.${'A'.repeat(20_000)}`, /at most 16384/],
      ['a link with a script in a field', `#${hashOf(sampleState(',"html":"<img src=x onerror=window.__injected=1>"'))}`, /unknown field `html`/],
      ['a link to a bundle over plain http elsewhere', `#${hashOf('{"device":"auto","inputs":{"kind":"bundle","url":"http://example.org/a.refpose.zip","bytes":1000},"expect":null}')}`, /neither https nor this page's own address/],
      ['a link to a depth file over plain http elsewhere', `#${hashOf(JSON.stringify(withReference(filesState, { depth: { url: 'http://example.org/depth.png' } })))}`, /neither https nor this page's own address/],
      ['a link to files with a depth unit of 1000 m', `#${hashOf(JSON.stringify(withReference(filesState, { unit: 1000 })))}`, /depth unit is 1000/],
    ];
    for (const [what, h, pattern] of bad) {
      const shown = await linkLine(page, `${base}/${h}`);
      check(shown.state === 'error' && pattern.test(shown.text), `[repro] ${what} is refused: "${shown.text}"`);
      await recordRefusal(what, shown.text);
    }
    check(await page.evaluate(() => window.__injected) === 0 && await page.locator('img[src="x"]').count() === 0, '[repro] no field of a link became HTML');
    check(problems.length === 0, `[repro] no page errors${problems.length ? `: ${problems.join('; ')}` : ''}`);
  } finally {
    await browser.close();
    server.close();
  }
}

// ---- Progress, cancel and the result drawn -----------------------------------------------------------

async function resultMode(base) {
  const browser = await chromium.launch({ executablePath: CHROMIUM, args: [...FLAGS, '--enable-unsafe-webgpu'] });
  try {
    const page = await browser.newPage();
    const problems = [];
    page.on('pageerror', (e) => problems.push(`page error: ${e.message}`));
    await recordStages(page);
    await page.goto(`${base}/?workers=2`);
    await page.waitForFunction(() => !document.getElementById('run').disabled, null, { timeout: 120_000 });
    await page.waitForFunction(() => ['ok', 'error'].includes(document.getElementById('q-seg').dataset.state), null, { timeout: 60_000 });
    await page.locator('#run').click();
    await page.waitForFunction(() => / of \d+ scored/.test(document.getElementById('stage').textContent), null, { timeout: 120_000 });
    const during = await page.locator('#stage').textContent();
    await page.locator('#cancel').click();
    await page.locator('#cancelled').waitFor({ state: 'visible', timeout: 5_000 });
    const ms = Number(await page.locator('#cancelled').getAttribute('data-ms'));
    check(ms < CANCEL_MS && await page.locator('#progress').isHidden() && !(await page.locator('#run').isDisabled()),
      `[cancel] Cancel during "${during}" stops the run in ${ms.toFixed(0)} ms < ${CANCEL_MS} and the page is ready`);
    // The fresh worker finds the masks again; the next run goes to the end.
    for (const p of ['ref', 'q']) check((await maskDone(page, p)).state === 'ok', `[cancel] the ${p === 'ref' ? 'reference' : 'query'} mask is found again`);
    await page.evaluate(() => { window.__stages = []; });
    await page.locator('#run').click();
    await page.locator('#result').waitFor({ state: 'visible', timeout: 300_000 });
    const error = Number(await page.locator('#result').getAttribute('data-error-deg'));
    check(error < MAX_BOX_ERROR_DEG, `[cancel] the run after the cancel: error ${error.toFixed(2)} deg < ${MAX_BOX_ERROR_DEG}`);
    const stages = await page.evaluate(() => window.__stages);
    const coarse = stages.filter((s) => /coarse stage at reduced size: \d+ of 2000 scored/.test(s));
    const refining = stages.filter((s) => /refining the best by gradient steps: \d+ of at most \d+, loss \d/.test(s));
    check(coarse.length >= 3 && refining.length >= 3, `[cancel] progress inside the stages: ${coarse.length} reports of the coarse stage ("${coarse[0]}"), ${refining.length} of the refinement ("${refining.at(-1)}")`);

    // The result drawn.
    const full = await page.locator('#c-full').evaluate((c) => ({ w: c.width, h: c.height, covered: Number(c.dataset.covered) }));
    const query = await page.locator('#ed-query canvas.base').evaluate((c) => ({ w: c.width, h: c.height }));
    check(full.w === query.w && full.h === query.h && full.covered > 1000,
      `[result] the estimate over the whole ${query.w}x${query.h} query: ${full.covered} pixels of mesh`);
    const points = Number(await page.locator('#c-loss').getAttribute('data-points'));
    check(points > 1, `[result] the refinement's loss curve has ${points} evaluations`);
    const thumbs = await page.locator('#thumbs .thumb').count();
    const listed = await page.locator('#topk li').count();
    check(thumbs === listed && thumbs > 1, `[result] a thumbnail for each of the ${listed} hypotheses`);
    // The flip check: each hypothesis says how its colours, its parts (the semantic maps) and the photo
    // under it agree.
    const captions = await page.locator('#thumbs .thumb span').allTextContents();
    const agreed = captions.map((c) => c.match(/agreement: colours (\d\.\d{3}), parts (\d\.\d{3}), photo (-?\d\.\d{3})/));
    check(agreed.every((m) => m && [m[1], m[2]].every((v) => Number(v) > 0 && Number(v) <= 1) && Math.abs(Number(m[3])) <= 1),
      `[result] every hypothesis shows its colour, parts and photo agreement ("${captions[0]}")`);
    await page.locator('#thumbs .thumb').nth(1).click();
    await page.waitForFunction(() => document.getElementById('c-full').dataset.chosen === '1', null, { timeout: 30_000 });
    check(/Hypothesis 2/.test(await page.locator('#full-caption').textContent()), '[result] a click on the second thumbnail draws it over the query');
    await page.waitForFunction(() => document.getElementById('c-orbit').dataset.turn === '0,0', null, { timeout: 30_000 });
    const orbit = page.locator('#c-orbit');
    await orbit.scrollIntoViewIfNeeded();
    const r = await orbit.boundingBox();
    await page.mouse.move(r.x + r.width / 2, r.y + r.height / 2);
    await page.mouse.down();
    await page.mouse.move(r.x + r.width / 2 + 120, r.y + r.height / 2, { steps: 6 });
    await page.mouse.up();
    await page.waitForFunction(() => document.getElementById('c-orbit').dataset.turn === '60,0', null, { timeout: 30_000 });
    const covered = Number(await orbit.getAttribute('data-covered'));
    check(covered > 500, `[result] a drag turns the mesh 60 degrees (${covered} pixels of mesh in the orbit view)`);
    await mkdir('out/e2e', { recursive: true });
    await page.screenshot({ path: 'out/e2e/result.png', fullPage: true });

    // The search shared among two workers gives what one worker alone gives.
    const outcome = async () => `${await page.locator('#matrix').textContent()} ${/Loss [0-9.]+ \(search [0-9.]+\)/.exec(await page.locator('#details').textContent())[0]}`;
    const shared = await outcome();
    check(/on 2 workers/.test(await page.locator('#details').textContent()), '[workers] the run searched on 2 workers');
    await page.fill('#workers', '1');
    await page.locator('#run').click();
    await page.waitForFunction(() => / on 1 worker;/.test(document.getElementById('details').textContent) && !document.getElementById('result').hidden, null, { timeout: 300_000 });
    const alone = await outcome();
    check(alone === shared, `[workers] one worker alone gives the same rotation and loss as two: ${alone}`);
    check(problems.length === 0, `[cancel] no page errors${problems.length ? `: ${problems.join('; ')}` : ''}`);
  } finally {
    await browser.close();
  }
}
