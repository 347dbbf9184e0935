// Reads `refpose eval --json` reports and prints what BENCHMARKS.md's "Semantic maps" section quotes beside
// the eval's own table: per report, the refined accuracies (symmetry-aware), how many pairs end more than
// 90 degrees off (gross flips) and how many have a hypothesis under 15 degrees among the search's top k;
// against the first report, the pairs each later one wins and loses at 15 degrees; and, where the records
// hold each hypothesis's agreement, the search's top k ranked again offline by w_rgb (1 - colours) +
// w (1 - parts) for several w (the init error of the pick, plain). With --init the accuracies, flips and
// wins are read at the search's pick instead of refined (as an init-only run, `eval --no-refine`, must be).
// Where the records hold each final estimate's view change (refined only), it counts the pairs off by 15
// degrees or more whose estimate looks at the mesh from 15 degrees or more nearer the reference's own view
// than the truth does, or farther.
//   node tests/bench/eval_compare.mjs [--init] BASE.json [OTHER.json ...]
import { readFileSync } from 'node:fs';

const args = process.argv.slice(2);
const stage = args.includes('--init') ? 'init' : 'refined';
const files = args.filter((a) => a !== '--init');
if (!files.length) {
  console.error('usage: node tests/bench/eval_compare.mjs [--init] BASE.json [OTHER.json ...]');
  process.exit(2);
}
const key = (p) => `${p.pair.obj} ${p.pair.ref} ${p.pair.query}`;
const pct = (n, of) => (100 * n / of).toFixed(1);
const accs = (errors) => [30, 15, 10, 5].map((t) => pct(errors.filter((e) => e < t).length, errors.length)).join(' / ');

let base = null;
for (const file of files) {
  const report = JSON.parse(readFileSync(file, 'utf8'));
  const pairs = report.pairs;
  if (pairs.some((p) => !p[stage])) {
    const hint = stage === 'refined' ? ' (an init-only run?): compare it with --init' : '';
    console.error(`${file} has pairs without a ${stage} result${hint}`);
    process.exit(2);
  }
  const byPair = new Map(pairs.map((p) => [key(p), p[stage].symmetric]));
  const errors = [...byPair.values()];
  const covered = pairs.filter((p) => p.top.some((h) => h.error_deg < 15)).length;
  console.log(`${file}: ${pairs.length} pairs; ${stage} @30/15/10/5 ${accs(errors)}; gross flips (> 90 deg) ` +
    `${errors.filter((e) => e > 90).length}; a top-k hypothesis under 15 deg ${pct(covered, pairs.length)}%`);
  // The record's view change is the final estimate's: refined.
  const viewed = stage === 'refined' ? pairs.filter((p) => p.view_change && p.refined.symmetric >= 15) : [];
  if (viewed.length) {
    const off = (p) => p.view_change.estimate_deg - p.view_change.truth_deg;
    console.log(`  of the ${viewed.length} pairs 15 deg or more off, estimated from 15 deg or more nearer ` +
      `the reference's view than the truth: ${viewed.filter((p) => off(p) <= -15).length}; farther: ` +
      `${viewed.filter((p) => off(p) >= 15).length}`);
  }
  if (base) {
    const both = [...byPair.keys()].filter((k) => base.has(k));
    const won = both.filter((k) => byPair.get(k) < 15 && base.get(k) >= 15).length;
    const lost = both.filter((k) => byPair.get(k) >= 15 && base.get(k) < 15).length;
    console.log(`  against ${files[0]} at 15 deg: ${won} pairs won, ${lost} lost of ${both.length}`);
  } else {
    base = byPair;
  }
  const agreed = pairs.filter((p) => p.top.length && p.top.every((h) => h.agreement));
  if (agreed.length === pairs.length) {
    const wRgb = report.config.search.w_rgb;
    for (const w of [0, 0.25, 0.5, 1, 1.5, 2, 3, 5]) {
      const picks = agreed.map((p) => {
        const score = (h) => wRgb * (1 - h.agreement.rgb) + w * (1 - (h.agreement.semantic ?? 1));
        return p.top.reduce((a, b) => (score(b) < score(a) ? b : a)).error_deg;
      });
      console.log(`  top ${agreed[0].top.length} picked with w_sem ${w}: init @30/15/10/5 ${accs(picks)}`);
    }
  }
}
