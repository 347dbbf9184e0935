// End to end in headless Chromium: the web app on 127.0.0.1 estimates the bundled sample's rotation.
// - auto: WebGPU is present but software (SwiftShader), so the CPU twins run, and say why;
// - kernels: the WebGPU kernels and the CPU twins, forced in turn on a small search (tests/e2e/small.json),
//   give the same rotation and loss;
// - no-webgpu: a browser without WebGPU says so and runs on the CPU;
// - upload: the sample's files given through the form as a user's own captures; a wrong depth unit and a
//   truncated mask are refused with messages that say what to fix.
// Usage: node tests/e2e/app.mjs [auto|kernels|nogpu|upload|all]   (screenshots in out/e2e/)
import { chromium } from 'playwright-core';
import { mkdir, readFile, writeFile } from 'node:fs/promises';
import { serve } from '../serve.mjs';

const CHROMIUM = process.env.CHROMIUM || '/usr/bin/chromium';
const FLAGS = ['--headless', '--no-sandbox', '--disable-quic', '--no-first-run',
  '--disable-background-networking', '--disable-component-update', '--disable-sync'];
const MAX_ERROR_DEG = 5;

function check(ok, what) {
  if (!ok) throw new Error(`e2e: ${what}`);
  console.log(`e2e: ok: ${what}`);
}

const SAMPLE = new URL('../../www/sample/test/000002/', import.meta.url);
const sampleFile = (p) => new URL(p, SAMPLE).pathname;

/** Fills the "own captures" form with the sample's files (K of each image from scene_camera.json). */
async function fillOwn(page, { unit, queryMask }) {
  const camera = JSON.parse(await readFile(sampleFile('scene_camera.json'), 'utf8'));
  await page.locator('#own summary').click();
  await page.setInputFiles('#ref-rgb', sampleFile('rgb/001107.png'));
  await page.setInputFiles('#ref-depth', sampleFile('depth_render/001107.png'));
  await page.setInputFiles('#ref-mask', sampleFile('mask_visib/001107_000000.png'));
  await page.fill('#ref-unit', String(unit));
  await page.setInputFiles('#q-rgb', sampleFile('rgb/000079.png'));
  await page.setInputFiles('#q-mask', queryMask);
  await page.uncheck('#q-same-k');
  for (const [prefix, im] of [['ref', '1107'], ['q', '79']]) {
    const k = camera[im].cam_K;
    for (const [n, v] of [['fx', k[0]], ['fy', k[4]], ['cx', k[2]], ['cy', k[5]]]) await page.fill(`#${prefix}-${n}`, String(v));
  }
  await page.locator('#load-own').click();
}

/** Opens the app with `query`, waits for its result and returns what it shows. */
async function runPage(base, name, { webgpu, query, before }) {
  const browser = await chromium.launch({
    executablePath: CHROMIUM,
    args: webgpu ? [...FLAGS, '--enable-unsafe-webgpu'] : FLAGS,
  });
  try {
    const page = await browser.newPage();
    const problems = [];
    page.on('pageerror', (e) => problems.push(`page error: ${e.message}`));
    page.on('console', (m) => { if (m.type() === 'error') problems.push(`console: ${m.text()}`); });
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
    return {
      notice,
      details,
      errorDeg: Number(await page.locator('#result').getAttribute('data-error-deg')),
      rows: matrix.map(Number),
      initRows: JSON.parse(await page.locator('#result').getAttribute('data-init-rows')),
      loss: Number(/Loss ([0-9.]+)/.exec(details)[1]),
      searchLoss: Number(/\(search ([0-9.]+)\)/.exec(details)[1]),
    };
  } finally {
    await browser.close();
  }
}

const angleBetween = (a, b) => {
  // Rows of two rotations, row-major 9: the angle of A^T B.
  let tr = 0;
  for (let i = 0; i < 3; i++) for (let k = 0; k < 3; k++) tr += a[3 * k + i] * b[3 * k + i];
  return (Math.acos(Math.min(1, Math.max(-1, (tr - 1) / 2))) * 180) / Math.PI;
};

const which = process.argv[2] || 'all';
const server = await serve(0);
const base = `http://127.0.0.1:${server.address().port}`;
try {
  if (which === 'auto' || which === 'all') {
    const r = await runPage(base, 'auto', { webgpu: true, query: 'config=fast&device=auto' });
    check(r.errorDeg < MAX_ERROR_DEG, `[auto] error ${r.errorDeg.toFixed(2)} deg < ${MAX_ERROR_DEG}`);
    check(/on cpu \(the WebGPU adapter is a software one/.test(r.details), '[auto] the software adapter hands over to the CPU twins, and says so');
  }
  if (which === 'kernels' || which === 'all') {
    const small = encodeURIComponent(await readFile(new URL('small.json', import.meta.url), 'utf8'));
    const gpu = await runPage(base, 'kernels-gpu', { webgpu: true, query: `config=${small}&device=gpu` });
    const cpu = await runPage(base, 'kernels-cpu', { webgpu: true, query: `config=${small}&device=cpu` });
    check(/search on gpu/.test(gpu.details) && /search on cpu/.test(cpu.details), '[kernels] WebGPU kernels, then CPU twins');
    // The same candidates score the same, so the searches pick the same pose; refinement then follows each
    // backend's own gradients.
    const searched = angleBetween(gpu.initRows, cpu.initRows);
    check(searched < 1e-3, `[kernels] WebGPU and CPU twins search to the same rotation (${searched.toFixed(5)} deg apart)`);
    check(Math.abs(gpu.searchLoss - cpu.searchLoss) < 1e-3, `[kernels] search losses ${gpu.searchLoss} and ${cpu.searchLoss} agree`);
    const refined = angleBetween(gpu.rows, cpu.rows);
    check(refined < 1, `[kernels] refined rotations within 1 deg: ${refined.toFixed(3)} deg apart`);
    check(Math.abs(gpu.loss - cpu.loss) < 0.03 * cpu.loss, `[kernels] refined losses ${gpu.loss} and ${cpu.loss} within 3%`);
  }
  if (which === 'nogpu' || which === 'all') {
    const r = await runPage(base, 'no-webgpu', { webgpu: false, query: 'config=fast' });
    check(/no WebGPU|no adapter/.test(r.notice), '[no-webgpu] the page says that WebGPU is missing');
    check(/search on cpu/.test(r.details), '[no-webgpu] ran on the CPU');
    check(r.errorDeg < MAX_ERROR_DEG, `[no-webgpu] error ${r.errorDeg.toFixed(2)} deg < ${MAX_ERROR_DEG}`);
  }
  if (which === 'upload' || which === 'all') {
    const own = await runPage(base, 'upload', {
      webgpu: false,
      query: 'config=fast',
      before: async (page) => {
        await page.locator('#run').waitFor({ state: 'visible' });
        await page.waitForFunction(() => !document.getElementById('run').disabled);
        await fillOwn(page, { unit: 0.001, queryMask: sampleFile('mask_visib/000079_000000.png') });
        await page.waitForFunction(() => document.getElementById('pair-status').textContent.includes('your captures'));
        await page.locator('#run').click();
      },
    });
    // The files are the sample's, so its ground truth scores the result: R_q R_r^T, row-major.
    const gt = JSON.parse(await readFile(sampleFile('scene_gt.json'), 'utf8'));
    const [rr, rq] = [gt['1107'][0].cam_R_m2c, gt['79'][0].cam_R_m2c];
    const rel = [0, 1, 2].flatMap((i) => [0, 1, 2].map((j) => [0, 1, 2].reduce((acc, k) => acc + rq[3 * i + k] * rr[3 * j + k], 0)));
    const err = angleBetween(own.rows, rel);
    check(err < MAX_ERROR_DEG, `[upload] the form's captures are estimated: ${err.toFixed(2)} deg from the ground truth`);
    const browser = await chromium.launch({ executablePath: CHROMIUM, args: FLAGS });
    try {
      const page = await browser.newPage();
      await page.goto(`${base}/`);
      await page.waitForFunction(() => !document.getElementById('run').disabled);
      const refused = async (what, options, pattern) => {
        await fillOwn(page, options);
        await page.locator('#run').click();
        await page.locator('#error').waitFor({ state: 'visible', timeout: 60_000 });
        const msg = await page.locator('#error').textContent();
        check(pattern.test(msg), `[upload] ${what} is refused: "${msg}"`);
      };
      await refused('depth in millimetres read as metres', { unit: 1, queryMask: sampleFile('mask_visib/000079_000000.png') }, /depth unit/);
      await page.reload();
      await page.waitForFunction(() => !document.getElementById('run').disabled);
      const mask = await readFile(sampleFile('mask_visib/000079_000000.png'));
      await mkdir('out/e2e', { recursive: true });
      await writeFile('out/e2e/truncated-mask.png', mask.subarray(0, mask.length >> 1));
      await refused('a truncated mask', { unit: 0.001, queryMask: 'out/e2e/truncated-mask.png' }, /query mask is not a readable image/);
    } finally {
      await browser.close();
    }
  }
} finally {
  server.close();
}
