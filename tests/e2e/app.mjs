// End to end in headless Chromium: the web app on 127.0.0.1 estimates the bundled sample's rotation.
// - auto: WebGPU is present but software (SwiftShader), so the CPU twins run, and say why;
// - kernels: the WebGPU kernels and the CPU twins, forced in turn on a small search (tests/e2e/small.json),
//   give the same rotation and loss;
// - no-webgpu: a browser without WebGPU says so and runs on the CPU.
// Usage: node tests/e2e/app.mjs [auto|kernels|nogpu|all]   (screenshots in out/e2e/)
import { chromium } from 'playwright-core';
import { mkdir, readFile } from 'node:fs/promises';
import { serve } from '../serve.mjs';

const CHROMIUM = process.env.CHROMIUM || '/usr/bin/chromium';
const FLAGS = ['--headless', '--no-sandbox', '--disable-quic', '--no-first-run',
  '--disable-background-networking', '--disable-component-update', '--disable-sync'];
const MAX_ERROR_DEG = 5;

function check(ok, what) {
  if (!ok) throw new Error(`e2e: ${what}`);
  console.log(`e2e: ok: ${what}`);
}

/** Opens the app with `query`, waits for its result and returns what it shows. */
async function runPage(base, name, { webgpu, query }) {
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
    await page.goto(`${base}/?run=1&${query}`);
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
    const apart = angleBetween(gpu.rows, cpu.rows);
    check(apart < 0.5, `[kernels] WebGPU and CPU twins agree: ${apart.toFixed(3)} deg apart`);
    // The same candidates score the same; refinement then follows each backend's own gradients.
    check(Math.abs(gpu.searchLoss - cpu.searchLoss) < 1e-3, `[kernels] search losses ${gpu.searchLoss} and ${cpu.searchLoss} agree`);
    check(Math.abs(gpu.loss - cpu.loss) < 0.03 * cpu.loss, `[kernels] refined losses ${gpu.loss} and ${cpu.loss} within 3%`);
  }
  if (which === 'nogpu' || which === 'all') {
    const r = await runPage(base, 'no-webgpu', { webgpu: false, query: 'config=fast' });
    check(/no WebGPU|no adapter/.test(r.notice), '[no-webgpu] the page says that WebGPU is missing');
    check(/search on cpu/.test(r.details), '[no-webgpu] ran on the CPU');
    check(r.errorDeg < MAX_ERROR_DEG, `[no-webgpu] error ${r.errorDeg.toFixed(2)} deg < ${MAX_ERROR_DEG}`);
  }
} finally {
  server.close();
}
