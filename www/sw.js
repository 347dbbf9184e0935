// The service worker: a second visit starts without the network. It answers this origin's requests only
// (anything else goes to the browser untouched) and keeps two kinds of responses in Cache Storage:
// - the build's large files, requested with their version in the query (pkg/refpose_bg.wasm?v=BUILD,
//   models/*.onnx?v=MODEL; worker.js asks for them so): cache first, as the version names their content.
//   They are kept in the cache of that version (refpose-app-BUILD, refpose-model-MODEL), whichever worker
//   answers, so a new build's files are never filed under the old build;
// - everything else (the page, its scripts, the sample): the network first, so an edited page is seen on the
//   next load; the cached copy when the network fails (offline, or the server is gone).
// pkg/version.js, written by tests/build_web.sh, names the build and the model (hashes of their bytes). A new
// build changes it, so the browser installs this worker again; the new one takes over at once and deletes
// the caches of other versions.
importScripts('pkg/version.js');

const { build: BUILD, model: MODEL } = self.REFPOSE_VERSION;
const APP = `refpose-app-${BUILD}`;
const KEEP = new Set([APP, `refpose-model-${MODEL}`]);
// What the page loads before this worker controls it (the first visit): fetched again at install.
const SHELL = ['./', 'app.js', 'style.css', 'phone/phone.css', 'phone/page.js', 'phone/video_frame.js',
  'worker.js', 'phone/worker.js', 'phone/zip_entry.js', 'live/page.js', 'ask.js', 'repro/page.js', 'result/drawn.js',
  'picture.js', 'pool/pool.js', 'pool/helper.js',
  'pkg/version.js', 'pkg/refpose.js'];

self.addEventListener('install', (event) => {
  event.waitUntil((async () => {
    const cache = await caches.open(APP);
    await cache.addAll(SHELL.map((path) => new Request(path, { cache: 'reload' })));
    await self.skipWaiting();
  })());
});

self.addEventListener('activate', (event) => {
  event.waitUntil((async () => {
    for (const name of await caches.keys()) {
      if (name.startsWith('refpose-') && !KEEP.has(name)) await caches.delete(name);
    }
    await self.clients.claim();
  })());
});

/** A response worth keeping: a whole 200 from this origin. */
const keepable = (res) => res.ok && res.status === 200 && res.type === 'basic';

/** The cache of a versioned large file (`v` in its query), or null for any other request. */
function versioned(url) {
  const v = url.searchParams.get('v');
  if (!v || !/^[0-9a-f]{8,64}$/.test(v)) return null;
  if (url.pathname.endsWith('/pkg/refpose_bg.wasm')) return `refpose-app-${v}`;
  if (/\/models\/[^/]+\.onnx$/.test(url.pathname)) return `refpose-model-${v}`;
  return null;
}

/** Keeps a copy of `res`, read into the cache while the page reads the response (and shows its
 * progress): the response is not held back until the copy is stored. */
function keep(event, cache, res) {
  if (cache && keepable(res)) event.waitUntil(cache.put(event.request, res.clone()).catch(() => {}));
  return res;
}

async function cacheFirst(event, name) {
  const hit = await caches.match(event.request);
  if (hit) return hit;
  const res = await fetch(event.request);
  // Made here if need be: a page of a new build asks for its wasm before the browser installs the new
  // build's worker, and that worker keeps this cache.
  return keep(event, await caches.open(name), res);
}

async function networkFirst(event) {
  const { request } = event;
  let res;
  try {
    res = await fetch(request);
  } catch (err) {
    // The page itself is kept once, whatever its query (?run=1&config=...).
    const hit = await caches.match(request, { cacheName: APP, ignoreSearch: request.mode === 'navigate' });
    if (hit) return hit;
    throw err;
  }
  // Not into a cache that a newer worker has deleted (this one may still answer a request or two).
  return keep(event, (await caches.has(APP)) ? await caches.open(APP) : null, res);
}

self.addEventListener('fetch', (event) => {
  const { request } = event;
  const url = new URL(request.url);
  if (request.method !== 'GET' || url.origin !== self.location.origin) return;
  const name = versioned(url);
  event.respondWith(name ? cacheFirst(event, name) : networkFirst(event));
});
