// The page: gathers a pair (the bundled sample or the user's files), hands it to the worker, shows the
// worker's progress and draws the result. All computing happens in worker.js.

const $ = (id) => document.getElementById(id);
const SAMPLE = { dir: 'sample/test/000002', obj: 5, reference: 1107, query: 79 };

const state = { pair: null, gt: null, isSample: false, useGpu: false, worker: null, timer: null };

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
  const rc = camera[reference];
  const relative = mul(rowsOf(gt[query][qi].cam_R_m2c), transpose(rowsOf(gt[reference][ri].cam_R_m2c)));
  return {
    pair: {
      reference: { rgb, depth, mask, unit: rc.depth_scale / 1000, k: kOf(rc.cam_K) },
      query: { rgb: qRgb, mask: qMask, k: kOf(camera[query].cam_K) },
    },
    gt: relative,
    label: `the bundled sample (object ${obj}, reference ${reference}, query ${query}; ` +
      `ground-truth rotation ${geodesicDeg(relative, [[1, 0, 0], [0, 1, 0], [0, 0, 1]]).toFixed(1)}°)`,
  };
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

async function loadOwn() {
  const k = kFrom('ref', 'reference');
  const unit = Number.parseFloat($('ref-unit').value);
  if (!(unit > 0)) throw new Error('give the depth unit in metres per raw value (0.001 for millimetres)');
  return {
    pair: {
      reference: {
        rgb: await fileBytes('ref-rgb', 'reference RGB image'),
        depth: await fileBytes('ref-depth', 'reference depth PNG'),
        mask: await fileBytes('ref-mask', 'reference mask'),
        unit,
        k,
      },
      query: {
        rgb: await fileBytes('q-rgb', 'query RGB image'),
        mask: await fileBytes('q-mask', 'query mask'),
        k: $('q-same-k').checked ? k : kFrom('q', 'query'),
      },
    },
    gt: null,
    label: 'your captures',
  };
}

async function choosePair(loader) {
  showError(null);
  try {
    const { pair, gt, label } = await loader();
    Object.assign(state, { pair, gt, isSample: loader === loadSample });
    $('pair-status').textContent = `Loaded ${label}.`;
    $('run').disabled = false;
  } catch (e) {
    showError(e.message);
  }
}

// ---- Running -------------------------------------------------------------------------------------------

function showError(message) {
  $('error').hidden = !message;
  $('error').textContent = message || '';
}

function setBusy(busy) {
  $('run').disabled = busy;
  $('load-sample').disabled = busy;
  $('load-own').disabled = busy;
  $('progress').hidden = !busy;
  clearInterval(state.timer);
  if (busy) {
    const t0 = performance.now();
    const tick = () => { $('elapsed').textContent = `${((performance.now() - t0) / 1000).toFixed(0)} s`; };
    tick();
    state.timer = setInterval(tick, 500);
  }
}

function run() {
  if (!state.pair) return;
  showError(null);
  setBusy(true);
  $('result').hidden = true;
  $('stage').textContent = 'starting…';
  $('bar').value = 0;
  state.worker.postMessage({
    type: 'run',
    pair: state.pair, // copied to the worker, so the pair can run again
    config: $('config').value,
    semantic: $('semantic').checked,
    device: state.useGpu ? $('device').value : 'cpu',
  });
}

function onMessage(e) {
  const m = e.data;
  if (m.type === 'progress') {
    $('stage').textContent = m.stage + '…';
    $('bar').value = m.fraction;
  } else if (m.type === 'error') {
    setBusy(false);
    showError(m.message);
  } else if (m.type === 'result') {
    setBusy(false);
    showResult(m);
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

/** The render blended over the query where it covers it. */
function overlay(query, render) {
  const out = new Uint8Array(query.rgba);
  for (let i = 0; i < out.length; i += 4) {
    if (render.rgba[i + 3] > 0) {
      for (let c = 0; c < 3; c++) out[i + c] = Math.round(0.4 * query.rgba[i + c] + 0.6 * render.rgba[i + c]);
    }
  }
  return { ...query, rgba: out };
}

function showResult({ summary, pictures, mesh, times }) {
  const rot = summary.relative_rotation;
  const err = state.gt ? geodesicDeg(rot.rows, state.gt) : null;
  $('headline').textContent = `Turned ${rot.angle_deg.toFixed(1)}° about (${rot.axis.map((v) => v.toFixed(3)).join(', ')})` +
    (err === null ? '' : ` — ${err.toFixed(2)}° from the sample's ground truth`);
  $('matrix').innerHTML = rot.rows.map((r) => `<tr>${r.map((v) => `<td>${v.toFixed(4)}</td>`).join('')}</tr>`).join('');
  const stages = summary.stages.map((s) => `${s.stage} ${s.candidates} rotations ${s.seconds.toFixed(2)} s`).join('; ');
  $('details').textContent = `Rotation from the reference camera to the query camera (rows). Loss ${summary.loss.toFixed(4)} ` +
    `(search ${summary.init.loss.toFixed(4)}); ${summary.config.name} search on ${summary.device}${summary.note ? ` (${summary.note})` : ''}; ` +
    `mesh ${mesh}; ${stages}; refinement ${summary.refine_seconds.toFixed(2)} s. In this tab: ` +
    Object.entries(times).map(([k, v]) => `${k} ${v.toFixed(2)} s`).join(', ') + '.';
  $('topk').innerHTML = summary.top_k.map((h) => {
    const e = state.gt ? `, ${geodesicDeg(h.relative_rotation.rows, state.gt).toFixed(1)}° from GT` : '';
    return `<li>${h.relative_rotation.angle_deg.toFixed(1)}° turn, loss ${h.loss.toFixed(4)}${e}</li>`;
  }).join('');
  const blob = new Blob([JSON.stringify(summary, null, 2)], { type: 'application/json' });
  $('download').href = URL.createObjectURL(blob);
  $('permalink').hidden = !state.isSample;
  if (state.isSample) {
    const p = new URLSearchParams({ config: $('config').value, semantic: $('semantic').checked ? '1' : '0', device: $('device').value, run: '1' });
    $('permalink').href = `${location.pathname}?${p}`;
  }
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

// ---- Start ---------------------------------------------------------------------------------------------

async function main() {
  state.worker = new Worker('worker.js', { type: 'module' });
  state.worker.onmessage = onMessage;
  state.worker.onerror = (e) => { setBusy(false); showError(`the worker failed: ${e.message || 'see the console'}`); };
  $('load-sample').onclick = () => choosePair(loadSample);
  $('load-own').onclick = () => choosePair(loadOwn);
  $('run').onclick = run;
  for (const id of ['c-ref-sem', 'c-q-sem', 'c-render', 'c-overlay']) $(id).closest('figure').hidden = true;
  state.useGpu = await checkGpu();
  if (!state.useGpu) $('device').value = 'cpu';
  const params = new URLSearchParams(location.search);
  const config = params.get('config');
  if (config && config.trim().startsWith('{')) {
    // A configuration's JSON (the "config" of a result): a link reproduces an exact run.
    $('config').add(new Option('custom, from the link', config, true, true));
  } else if (config) {
    $('config').value = config;
  }
  if (params.get('semantic') === '0') $('semantic').checked = false;
  if (['auto', 'gpu', 'cpu'].includes(params.get('device'))) $('device').value = params.get('device');
  await choosePair(loadSample);
  if (params.get('run') === '1') run();
}

main();
