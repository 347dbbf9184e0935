// Questions to the worker that are answered at once, outside a run (worker.js, `ask`): each gets an id,
// and the worker's answer resolves or rejects its promise.

let worker = null;
let asked = 0;
const pending = new Map();

/** The page's handle on the worker (app.js's, which a cancel keeps). */
export function askThrough(handle) {
  worker = handle;
}

/** Asks the worker `op` with `args`; resolves to its value. */
export function ask(op, args = {}) {
  const id = ++asked;
  worker.postMessage({ type: 'ask', id, op, args });
  return new Promise((ok, fail) => pending.set(id, { ok, fail }));
}

/** The worker's answer to `ask`. */
export function onAnswer(m) {
  const p = pending.get(m.id);
  pending.delete(m.id);
  if (!p) return;
  if (m.error) p.fail(new Error(m.error));
  else p.ok(m.value);
}

/** The worker was replaced (a run was cancelled): its questions will not be answered. */
export function onWorkerReset() {
  for (const p of pending.values()) p.fail(new Error('the run was cancelled'));
  pending.clear();
}
