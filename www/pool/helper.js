// A helper worker of pool.js: its own instance of the module the estimating worker compiled, the scoring
// setups it was given, and the losses of the shares it is asked for (or the semantic group's part of a
// refinement evaluation), in the order asked.
import init, { HelperScorer } from '../pkg/refpose.js';

let ready = null;
const setups = new Map();
const messageOf = (err) => String(err && err.message ? err.message : err);

function handle(m) {
  if (m.type === 'open') {
    setups.set(m.handle, (() => {
      try {
        return new HelperScorer(m.setup);
      } catch (err) {
        return messageOf(err);
      }
    })());
  } else if (m.type === 'close') {
    const s = setups.get(m.handle);
    if (s instanceof HelperScorer) s.free();
    setups.delete(m.handle);
  } else if (m.type === 'score' || m.type === 'gradient') {
    const s = setups.get(m.handle);
    try {
      if (!(s instanceof HelperScorer)) throw new Error(s || `no setup ${m.handle}`);
      const losses = m.type === 'score' ? s.losses(m.poses) : s.semanticGradient(m.poses);
      postMessage({ id: m.id, losses }, [losses.buffer]);
    } catch (err) {
      postMessage({ id: m.id, error: messageOf(err) });
    }
  }
}

let queue = Promise.resolve();
onmessage = (e) => {
  const m = e.data;
  if (m.type === 'init') {
    ready = init({ module_or_path: m.module });
    return;
  }
  queue = queue.then(() => ready).then(() => handle(m), (err) => {
    if (m.id) postMessage({ id: m.id, error: `its wasm did not start: ${messageOf(err)}` });
  });
};
