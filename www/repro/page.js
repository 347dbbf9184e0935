// Reproduction in the page: the last run's bundle downloaded, a link to it (or to the user's own files)
// once it is published, bundles opened (chosen or dropped) and rerun beside their recorded result, and
// links read when the page opens. A link's state is read by the wasm (readLink: strict, capped); the files
// it names (a bundle, or a user's captures) are fetched only after the user has seen each address and size
// and agreed, only over https or from this page's origin, and never past the size the link states. Everything a link or a bundle says reaches the page as text, never HTML.

import { ask } from '../ask.js';

const $ = (id) => document.getElementById(id);

/** The app's hooks: {busy(), start(message), openSample(state), openFiles(state, fetched), filesLink(base),
 * device()}. */
let app = null;

const mb = (n) => (n / 1e6).toFixed(n < 1e6 ? 3 : 1);

/** The link status line in the header: what a link does, or why it cannot be opened. */
function linkStatus(text, kind) {
  const el = $('link-status');
  el.hidden = !text;
  el.textContent = text || '';
  el.className = kind === 'error' ? 'error' : 'note';
  el.dataset.state = kind || '';
}

/** Whether the page may fetch `url`: https, or this page's own origin; no user names. */
function fetchable(url) {
  let u;
  try {
    u = new URL(url);
  } catch {
    return false;
  }
  return !u.username && !u.password && (u.protocol === 'https:' || u.origin === location.origin);
}

/** Fetches a file a link names (`what` it is, for messages), at most `bytes` bytes (the link's
 * statement), showing the bytes as they come. */
async function fetchFile({ what, url, bytes }) {
  if (!fetchable(url)) throw new Error(`refpose fetches only https addresses or this page's own, not ${url}`);
  const res = await fetch(url, { credentials: 'omit', cache: 'no-store' }).catch((err) => {
    throw new Error(`cannot fetch ${url} (${err.message}); the server may not allow this page (CORS), or you are offline`);
  });
  if (!res.ok) throw new Error(`cannot fetch ${url} (HTTP ${res.status})`);
  if (!fetchable(res.url)) throw new Error(`${url} redirected to ${res.url}, which refpose does not fetch from`);
  const reader = res.body.getReader();
  const parts = [];
  let got = 0;
  for (;;) {
    const { done, value } = await reader.read();
    if (done) break;
    got += value.byteLength;
    if (got > bytes) {
      reader.cancel();
      throw new Error(`${url} sends more than the ${bytes} bytes the link states: stopped (the file there is not the one the link was made for)`);
    }
    parts.push(value);
    linkStatus(`Downloading the ${what}: ${mb(got)} of ${mb(bytes)} MB…`, 'busy');
  }
  if (got !== bytes) throw new Error(`${url} holds ${got} bytes, the link states ${bytes}: the file there is not the one the link was made for`);
  const out = new Uint8Array(got);
  let at = 0;
  for (const p of parts) { out.set(p, at); at += p.byteLength; }
  return out;
}

/** The name of a file at an address, for messages. */
const fileName = (url) => decodeURIComponent(new URL(url).pathname.split('/').pop() || 'bundle');

/** Asks before the link's files (a bundle, or a user's captures) are fetched, then fetches and reruns them. */
function askToFetch(state, fetches) {
  const panel = $('link-consent');
  const total = fetches.reduce((n, f) => n + f.bytes, 0);
  const hosts = [...new Set(fetches.map((f) => f.host))].join(', ');
  $('link-consent-text').textContent = state.inputs.kind === 'bundle'
    ? `This link reruns a reproduction bundle from ${hosts}: ${fetches[0].url} (${mb(total)} MB). Nothing is downloaded until you agree.`
    : `This link reruns an estimate on ${fetches.length} files from ${hosts} (${mb(total)} MB in all). Nothing is downloaded until you agree.`;
  $('link-consent-files').replaceChildren(...fetches.map((f) => {
    const li = document.createElement('li');
    li.textContent = `${f.what}: ${f.url} (${mb(f.bytes)} MB)`;
    return li;
  }));
  panel.hidden = false;
  linkStatus(`The link asks to download ${fetches.length > 1 ? `${fetches.length} files` : 'a bundle'}: see below the pair.`, 'consent');
  $('link-consent-no').onclick = () => {
    panel.hidden = true;
    linkStatus('Nothing was downloaded: the link was not followed.', 'declined');
  };
  $('link-consent-yes').onclick = async () => {
    panel.hidden = true;
    try {
      const got = {};
      for (const f of fetches) got[f.what] = { bytes: await fetchFile(f), host: f.host };
      if (state.inputs.kind === 'bundle') {
        linkStatus(`Rerunning the bundle from ${hosts}…`, 'busy');
        app.start({ type: 'reproduce', bytes: got.bundle.bytes, name: fileName(fetches[0].url), device: state.device, expect: state.expect });
      } else {
        linkStatus(`Rerunning the estimate on the files from ${hosts}…`, 'busy');
        await app.openFiles(state, got);
      }
    } catch (err) {
      linkStatus(`This link cannot be followed: ${err.message}`, 'error');
    }
  };
}

/** Opens the page's link (its hash), if it has one; resolves to whether it did something. */
export async function openLink() {
  if (location.hash.length <= 1) return false;
  let info;
  try {
    info = await ask('read-link', { hash: location.hash, origin: location.origin });
  } catch (err) {
    linkStatus(err.message.replace(/^this link/, 'This link'), 'error');
    return false;
  }
  const { state, fetches } = info;
  if (fetches.length) {
    askToFetch(state, fetches);
    return false;
  }
  linkStatus('The link reruns the bundled sample with its settings and compares the result with the one it states.', 'sample');
  await app.openSample(state);
  return true;
}

/** Reads a chosen or dropped bundle and reruns it. */
async function openFile(file) {
  if (app.busy()) return;
  if (file.size > 200 * 1024 * 1024) {
    linkStatus(`${file.name} is ${(file.size / 1e6).toFixed(0)} MB: a bundle is at most 200 MB`, 'error');
    return;
  }
  linkStatus(`Rerunning the bundle ${file.name}…`, 'busy');
  app.start({ type: 'reproduce', bytes: new Uint8Array(await file.arrayBuffer()), name: file.name, device: app.device(), expect: null });
}

const angleOf = (rows) => (Math.acos(Math.min(1, Math.max(-1, (rows[0][0] + rows[1][1] + rows[2][2] - 1) / 2))) * 180) / Math.PI;

/** The recorded and the rerun result side by side, and whether they match. */
export function showReproduction(m) {
  const panel = $('repro-result');
  const r = m.reproduction;
  panel.hidden = !r;
  if (!r) return;
  const a = r.agreement;
  const rows = [
    [r.bundle ? `recorded in ${r.bundle} (refpose ${r.refpose})` : 'stated by the link', r.expected],
    ['rerun in this tab', r.rerun],
  ];
  const body = $('repro-table').querySelector('tbody');
  body.replaceChildren(...rows.map(([who, e]) => {
    const tr = document.createElement('tr');
    for (const text of [who, e.backend, e.loss.toFixed(6), `${angleOf(e.relative_rotation).toFixed(3)}° turn`]) {
      const td = document.createElement('td');
      td.textContent = text;
      tr.append(td);
    }
    return tr;
  }));
  const apart = `${a.rotation_deg.toFixed(4)}° apart, loss changed by ${(100 * a.loss_change).toFixed(4)}%`;
  let verdict;
  if (!a.reproduced) verdict = `Does not reproduce: ${apart}; ${a.rule}.`;
  else if (a.same_backend) verdict = 'Reproduced: the rerun is identical to the recorded result (same backend).';
  else verdict = `Reproduced on another backend: ${apart}, within the bound (${a.rule}).`;
  $('repro-verdict').textContent = verdict;
  $('repro-verdict').className = a.reproduced ? 'headline' : 'headline error';
  panel.dataset.state = a.reproduced ? 'match' : 'mismatch';
  panel.dataset.rotationDeg = String(a.rotation_deg);
  const notes = [];
  if (r.frames) notes.push(`Reference: ${r.frames.reference}. Query: ${r.frames.query}.`);
  if (r.modelNote) notes.push(`Note: ${r.modelNote}.`);
  $('repro-note').textContent = notes.join(' ');
  linkStatus(verdict, a.reproduced ? 'match' : 'mismatch');
}

/** After each run: the link that reruns it (the sample's, or a files link's), and the links to the
 * bundle or to the user's own files once published. */
export function showLinks(m) {
  $('permalink').hidden = !m.link;
  if (m.link) $('permalink').href = `${location.pathname}#${m.link}`;
  for (const id of ['bundle-link', 'files-link']) $(id).hidden = true;
  for (const id of ['bundle-link-note', 'files-link-note']) $(id).textContent = '';
  for (const id of ['bundle-url', 'files-url']) $(id).value = '';
}

/** A link to what the run published (`kind`: its bundle, or its own files) at the https address the
 * user gives in `${kind}-url`. `question(address)` is the worker's question that makes it, {op, args},
 * or {error} where there can be none; `done` is what the note says once the link is there. */
async function makePublishedLink(kind, question, done) {
  const [link, note] = [$(`${kind}-link`), $(`${kind}-link-note`)];
  const address = $(`${kind}-url`).value.trim();
  link.hidden = true;
  if (!address) return;
  if (!fetchable(address)) {
    note.textContent = `${address} is not an https address (nor this page's own): a link may only name those`;
    return;
  }
  const { op, args, error } = question(address);
  if (error) {
    note.textContent = `No link: ${error}.`;
    return;
  }
  try {
    const hash = await ask(op, args);
    link.href = `${location.origin}${location.pathname}#${hash}`;
    link.hidden = false;
    note.textContent = done;
  } catch (err) {
    note.textContent = err.message;
  }
}

/** A link to the run's bundle once it is published at the address the user gives. */
function bundleLinkQuestion(url) {
  return { op: 'bundle-link', args: { url, device: app.device() } };
}

/** A link to the run's own files once they are published in the folder the user gives. */
function filesLinkQuestion(base) {
  const { inputs, error } = app.filesLink(base);
  return error ? { error } : { op: 'files-link', args: { inputs, device: app.device() } };
}

async function downloadBundle() {
  const button = $('bundle-download');
  button.disabled = true;
  try {
    const bytes = await ask('bundle');
    const a = document.createElement('a');
    a.href = URL.createObjectURL(new Blob([bytes], { type: 'application/zip' }));
    const stamp = new Date().toISOString().slice(0, 19).replace(/[-:]/g, '').replace('T', '-');
    a.download = `refpose-${stamp}.refpose.zip`;
    a.click();
    setTimeout(() => URL.revokeObjectURL(a.href), 60_000);
    $('bundle-link-note').textContent = `The bundle is ${mb(bytes.length)} MB. Publish it at an https address and give the address here for a link that reruns it.`;
  } catch (err) {
    $('bundle-link-note').textContent = `No bundle: ${err.message}`;
  } finally {
    button.disabled = false;
  }
}

export function setupRepro(hooks) {
  app = hooks;
  $('bundle-file').onchange = () => {
    const f = $('bundle-file').files[0];
    $('bundle-file').value = '';
    if (f) openFile(f);
  };
  $('bundle-download').onclick = downloadBundle;
  $('bundle-url').onchange = () => makePublishedLink('bundle', bundleLinkQuestion,
    'Anyone who opens it is shown the host and size, and reruns the bundle after agreeing.');
  $('files-url').onchange = () => makePublishedLink('files', filesLinkQuestion,
    'Anyone who opens it is shown each file\'s address and size, and reruns the estimate after agreeing.');
  // A bundle dropped anywhere on the page is rerun; other files are left to their own fields.
  document.addEventListener('dragover', (e) => {
    if (e.dataTransfer && [...e.dataTransfer.items].some((i) => i.kind === 'file')) e.preventDefault();
  });
  document.addEventListener('drop', (e) => {
    const files = e.dataTransfer ? [...e.dataTransfer.files] : [];
    if (!files.length) return;
    e.preventDefault();
    const bundle = files.find((f) => f.name.endsWith('.refpose.zip'));
    if (bundle) openFile(bundle);
    else linkStatus('Drop a reproduction bundle (NAME.refpose.zip) here; captures go in the fields of section 1.', 'error');
  });
  window.addEventListener('hashchange', () => { if (!app.busy()) openLink(); });
}
