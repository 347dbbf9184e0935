// Helper workers that score shares of the search's stages (crate/solve/share.rs) for the worker that runs
// the estimate: each its own wasm instance, made from the module that worker compiled, so the tab's search
// runs on as many cores as there are helpers and it. The Rust side (crate/web_pool.rs, `Pool`) calls:
//   count: the helpers;
//   open(setup): gives each helper a copy of a scoring setup's bytes; returns the handle that names it;
//   score(handle, helper, poses): one helper's losses of poses (12 numbers each), a Promise of a
//     Float32Array;
//   gradient(handle, helper, pose): one helper's part of a refinement evaluation at a pose, a Promise of a
//     Float32Array (the semantic group's gradient, then its MS-SSIM);
//   close(handle): the helpers drop that setup.
// The helpers answer in the order asked; a helper that fails rejects what it was asked and is replaced.

export class Pool {
  /** A pool of no helpers yet, to be made from the compiled `module`. */
  constructor(module) {
    this.module = module;
    this.helpers = [];
    this.pending = new Map();
    this.asked = 0;
    this.handles = 0;
  }

  get count() {
    return this.helpers.length;
  }

  /** Starts or stops helpers until there are `n`. */
  resize(n) {
    while (this.helpers.length > n) this.stop(this.helpers.pop());
    while (this.helpers.length < n) this.helpers.push(this.start());
  }

  start() {
    const worker = new Worker(new URL('./helper.js', import.meta.url), { type: 'module' });
    const helper = { worker, asked: new Set() };
    worker.onmessage = (e) => this.answered(helper, e.data);
    worker.onerror = (e) => {
      e.preventDefault();
      this.failed(helper, `it stopped (${e.message || 'its script did not load'})`);
    };
    worker.postMessage({ type: 'init', module: this.module });
    return helper;
  }

  stop(helper) {
    helper.worker.terminate();
    this.reject(helper, 'it was stopped');
  }

  /** Rejects what `helper` was asked and puts a fresh helper in its place. */
  failed(helper, why) {
    const i = this.helpers.indexOf(helper);
    if (i < 0) return;
    this.reject(helper, why);
    helper.worker.terminate();
    this.helpers[i] = this.start();
  }

  reject(helper, why) {
    for (const id of helper.asked) {
      this.pending.get(id)?.reject(new Error(`${why}: run again, or with fewer workers`));
      this.pending.delete(id);
    }
    helper.asked.clear();
  }

  answered(helper, { id, losses, error }) {
    const p = this.pending.get(id);
    helper.asked.delete(id);
    this.pending.delete(id);
    if (!p) return;
    if (error) p.reject(new Error(error));
    else p.resolve(losses);
  }

  open(setup) {
    const handle = ++this.handles;
    for (const { worker } of this.helpers) {
      // A copy: `setup` is a view of the wasm memory, which must not be cloned whole.
      const bytes = setup.slice();
      worker.postMessage({ type: 'open', handle, setup: bytes }, [bytes.buffer]);
    }
    return handle;
  }

  score(handle, helper, poses) {
    return this.ask('score', handle, helper, poses);
  }

  gradient(handle, helper, pose) {
    return this.ask('gradient', handle, helper, pose);
  }

  /** Asks helper `helper` for the numbers of `type` at `poses` under setup `handle`. */
  ask(type, handle, helper, poses) {
    const id = ++this.asked;
    const h = this.helpers[helper];
    const numbers = poses.slice();
    return new Promise((resolve, reject) => {
      if (!h) {
        reject(new Error(`there is no helper ${helper}`));
        return;
      }
      this.pending.set(id, { resolve, reject });
      h.asked.add(id);
      h.worker.postMessage({ type, handle, id, poses: numbers }, [numbers.buffer]);
    });
  }

  close(handle) {
    for (const { worker } of this.helpers) worker.postMessage({ type: 'close', handle });
  }
}
