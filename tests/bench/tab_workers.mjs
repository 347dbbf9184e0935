// The tab's search on one worker against several (issue 17): headless Chromium runs the bundled sample
// (its boxes, the fast configuration with semantic maps, the CPU twins) with each worker count in turn,
// `rounds` times, alternating, and prints each stage's median seconds per count and the ratio of the
// medians against one worker. The result must not depend on the count: every run's rotation and loss is
// checked to be the one of the first.
// Needs www/pkg (tests/build_web.sh):  node tests/bench/tab_workers.mjs [rounds, default 3] [counts, default 1,2]
import { chromium } from 'playwright-core';
import { serve } from '../serve.mjs';

const CHROMIUM = process.env.CHROMIUM || '/usr/bin/chromium';
const rounds = Number(process.argv[2] ?? 3);
const counts = (process.argv[3] ?? '1,2').split(',').map(Number);

/** One run: the page's own stage seconds, and what must not change. */
async function once(browser, base, workers) {
  const page = await (await browser.newContext()).newPage();
  try {
    await page.goto(`${base}/?run=1&config=fast&device=auto&workers=${workers}`);
    await page.locator('#result').waitFor({ state: 'visible', timeout: 300_000 });
    const details = await page.locator('#details').textContent();
    const seconds = {};
    for (const [, stage, s] of details.matchAll(/(coarse|full|depth|local) \d+ rotations ([0-9.]+) s/g)) seconds[stage] = Number(s);
    seconds.refinement = Number(/refinement ([0-9.]+) s/.exec(details)[1]);
    seconds.estimate = Number(/estimate ([0-9.]+) s/.exec(details)[1]);
    const on = /on (\d+) workers?/.exec(details);
    if (!on || Number(on[1]) !== workers) throw new Error(`asked for ${workers} workers, the page says: ${details}`);
    return { seconds, outcome: `${await page.locator('#matrix').textContent()} ${/Loss [0-9.]+ \(search [0-9.]+\)/.exec(details)[0]}` };
  } finally {
    await page.close();
  }
}

const median = (v) => {
  const s = [...v].sort((a, b) => a - b);
  return s.length % 2 ? s[(s.length - 1) / 2] : (s[s.length / 2 - 1] + s[s.length / 2]) / 2;
};

const server = await serve(0);
const base = `http://127.0.0.1:${server.address().port}`;
const browser = await chromium.launch({ executablePath: CHROMIUM, args: ['--headless', '--no-sandbox', '--enable-unsafe-webgpu'] });
const runs = Object.fromEntries(counts.map((n) => [n, []]));
let first = null;
try {
  for (let r = 0; r < rounds; r++) {
    for (const n of counts) {
      const { seconds, outcome } = await once(browser, base, n);
      first ??= outcome;
      if (outcome !== first) throw new Error(`${n} workers gave another result: ${outcome} against ${first}`);
      runs[n].push(seconds);
      console.log(`round ${r + 1}, ${n} worker(s): ${JSON.stringify(seconds)}`);
    }
  }
} finally {
  await browser.close();
  server.close();
}
const stages = Object.keys(runs[counts[0]][0]);
console.log(`\n| stage | ${counts.map((n) => `${n} worker${n > 1 ? 's' : ''} s`).join(' | ')} | ${counts.slice(1).map((n) => `1 / ${n}`).join(' | ')} |`);
console.log(`| --- |${counts.map(() => ' ---: |').join('')}${counts.slice(1).map(() => ' ---: |').join('')}`);
for (const stage of stages) {
  const m = counts.map((n) => median(runs[n].map((s) => s[stage])));
  console.log(`| ${stage} | ${m.map((v) => v.toFixed(2)).join(' | ')} | ${m.slice(1).map((v) => (m[0] / v).toFixed(2)).join(' | ')} |`);
}
console.log(`\nEvery run gave the same result: ${first}`);
