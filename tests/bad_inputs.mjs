// The bad-input table in README.md ("Bad input"), rendered from the cases the tests check: every native
// test that checks a refusal records it (tests/common/mod.rs, `refused`) under the cargo target's tmp
// folder, and so does the web app's end-to-end test (tests/e2e/app.mjs, `refused`, after `cargo test`),
// so the table says exactly what the tests saw and cannot drift from them.
// Usage: node tests/bad_inputs.mjs --check|--write [RECORDS_DIR]   (default: target/tmp/bad-inputs)
import fs from 'node:fs';
import path from 'node:path';

const [mode, dir = path.join(process.env.CARGO_TARGET_DIR || 'target', 'tmp', 'bad-inputs')] =
  process.argv.slice(2);
if (mode !== '--check' && mode !== '--write') {
  console.error('usage: node tests/bad_inputs.mjs --check|--write [RECORDS_DIR]');
  process.exit(2);
}
const BEGIN = '<!-- bad-inputs: rendered by `node tests/bad_inputs.mjs --write` from the tests\' cases; do not edit -->';
const END = '<!-- bad-inputs end -->';

if (!fs.existsSync(dir)) {
  console.error(`no records in ${dir}: run the native tests first (cargo test)`);
  process.exit(1);
}
const cell = (s) => String(s).replace(/\|/g, '\\|').replace(/\s*\n\s*/g, ' ');
const rows = fs.readdirSync(dir).filter((f) => f.endsWith('.json'))
  .map((f) => JSON.parse(fs.readFileSync(path.join(dir, f), 'utf8')))
  .sort((a, b) => a.input.localeCompare(b.input) || a.where.localeCompare(b.where));
const table = [
  BEGIN,
  '',
  '| what is wrong | where | what the user is told |',
  '| --- | --- | --- |',
  ...rows.map((r) => `| ${cell(r.input)} | ${cell(r.where)} | ${cell(r.message)} |`),
  '',
  END,
].join('\n');

const readme = fs.readFileSync('README.md', 'utf8');
const [start, end] = [readme.indexOf(BEGIN), readme.indexOf(END)];
if (start < 0 || end < start) {
  console.error('README.md has no bad-input table between its markers');
  process.exit(1);
}
const now = readme.slice(start, end + END.length);
if (mode === '--write') {
  fs.writeFileSync('README.md', readme.slice(0, start) + table + readme.slice(end + END.length));
  console.log(`bad-input table: ${rows.length} cases written into README.md`);
} else if (now !== table) {
  // Say which rows differ: a CI run on another machine leaves only this log to go by.
  const lines = (t) => new Set(t.split('\n'));
  const [readmeRows, testedRows] = [lines(now), lines(table)];
  for (const row of readmeRows) if (!testedRows.has(row)) console.error(`in README.md, not seen by the tests: ${row}`);
  for (const row of testedRows) if (!readmeRows.has(row)) console.error(`seen by the tests, not in README.md: ${row}`);
  console.error('README.md\'s bad-input table is not what the tests checked: run `node tests/bad_inputs.mjs --write`');
  process.exit(1);
} else {
  console.log(`bad-input table: ${rows.length} cases, as the tests checked them`);
}
