// Live mode: a camera (getUserMedia) or a video file played in a loop is the query. A frozen frame is
// estimated like any other query (a box dragged on it in the editors, then app.js's run); after that every
// new frame goes to the worker's tracker, one at a time: a frame is grabbed only once the last one is
// answered, so frames that arrive while a step runs are dropped, never queued. The same code follows a
// camera and a video file, which is how the tracking is tested. A track lost for long asks for a full
// estimate: the frame it lost the object in is frozen with the box where its colours are most and
// estimated like any frozen frame (progress and cancel as for a run), and the tracker takes that pose only
// if it scores like a tracked frame; meanwhile frames are dropped.
const $ = (id) => document.getElementById(id);

/** The horizontal field of view assumed for a camera's K until one is typed in (a common webcam's). */
const ASSUMED_HFOV_DEG = 60;
/** Seconds over which the tracked frame rate is counted. */
const RATE_WINDOW_S = 2;

const live = {
  worker: null, // the page's worker (worker.js), which holds the tracker
  freeze: null, // app.js: loads the reference with a frozen frame (PNG bytes, K, K's note, a box) as the query
  estimate: null, // app.js: estimates the frozen frame for the tracker it holds (a full search)
  busy: null, // app.js: whether an estimate runs
  stream: null,
  source: '', // what plays: a camera's label or a file's name
  tracking: false,
  waiting: false, // a frame is with the worker
  ready: false, // the worker holds a tracker made from the last estimate of a frozen frame
  fullSearch: false, // a full estimate for the lost tracker runs
  lines: [], // the recording: one JSON object per tracked frame
  answered: [], // times (s) of the recent answers, for the frame rate
  t0: 0,
  sent: 0,
  grabs: 0, // frames grabbed so far; each recorded line names the grab it tracked
};

const video = () => $('live-video');

/** K as typed (or guessed) in the fields, or null where one is not a number. */
function typedK() {
  const k = ['fx', 'fy', 'cx', 'cy'].map((n) => Number.parseFloat($(`live-${n}`).value));
  return k.every(Number.isFinite) ? k : null;
}

/** Fills K from the assumed field of view where nothing is typed, and says that it is a guess. */
function guessK(width, height) {
  const typed = ['fx', 'fy', 'cx', 'cy'].some((n) => $(`live-${n}`).value.trim() && !$(`live-${n}`).dataset.guessed);
  if (typed) return;
  const f = (width / 2) / Math.tan((ASSUMED_HFOV_DEG / 2) * Math.PI / 180);
  const values = { fx: f, fy: f, cx: (width - 1) / 2, cy: (height - 1) / 2 };
  for (const [n, v] of Object.entries(values)) {
    $(`live-${n}`).value = v.toFixed(1);
    $(`live-${n}`).dataset.guessed = '1';
  }
  $('live-k-note').textContent = `approximate: a ${ASSUMED_HFOV_DEG}° horizontal field of view is assumed; type your camera's K for better rotations`;
}

function onTypedK() {
  for (const n of ['fx', 'fy', 'cx', 'cy']) delete $(`live-${n}`).dataset.guessed;
  $('live-k-note').textContent = 'as typed';
}

function showSource() {
  const v = video();
  if (!v.videoWidth) return;
  $('live-source').textContent = `${live.source}: ${v.videoWidth}x${v.videoHeight}`;
  guessK(v.videoWidth, v.videoHeight);
  $('live-freeze').disabled = false;
}

async function listCameras() {
  if (!navigator.mediaDevices || !navigator.mediaDevices.enumerateDevices) return;
  const select = $('live-camera');
  const chosen = select.value;
  const cams = (await navigator.mediaDevices.enumerateDevices()).filter((d) => d.kind === 'videoinput');
  select.replaceChildren(new Option('default camera', ''), ...cams.map((d, i) => new Option(d.label || `camera ${i + 1}`, d.deviceId)));
  select.value = chosen;
}

function stopSource() {
  stopTracking();
  if (live.stream) for (const t of live.stream.getTracks()) t.stop();
  live.stream = null;
  const v = video();
  v.pause();
  v.srcObject = null;
  v.removeAttribute('src');
}

async function startCamera() {
  if (!navigator.mediaDevices || !navigator.mediaDevices.getUserMedia) {
    $('live-source').textContent = 'This browser gives no camera to pages (it needs https or localhost): play a video file instead.';
    return;
  }
  stopSource();
  const id = $('live-camera').value;
  try {
    live.stream = await navigator.mediaDevices.getUserMedia({ video: id ? { deviceId: { exact: id } } : { width: { ideal: 640 } }, audio: false });
  } catch (err) {
    $('live-source').textContent = `No camera: ${err.message || err.name} (allow the camera, or play a video file instead).`;
    return;
  }
  const track = live.stream.getVideoTracks()[0];
  live.source = track ? track.label || 'camera' : 'camera';
  const v = video();
  v.srcObject = live.stream;
  await v.play();
  await listCameras();
  showSource();
}

async function playFile() {
  const f = $('live-file').files[0];
  if (!f) return;
  stopSource();
  const v = video();
  v.src = URL.createObjectURL(f);
  v.loop = true;
  live.source = f.name;
  try {
    await v.play();
  } catch (err) {
    $('live-source').textContent = `${f.name} does not play in this browser (${err.message || err.name}): try an MP4 (H.264) or WebM file.`;
    return;
  }
  showSource();
}

/** The current video frame as RGBA (through the hidden canvas the frames are read from). */
function grab() {
  const v = video();
  const c = $('live-grab');
  c.width = v.videoWidth;
  c.height = v.videoHeight;
  const ctx = c.getContext('2d', { willReadFrequently: true });
  ctx.drawImage(v, 0, 0);
  live.grabs += 1;
  return ctx.getImageData(0, 0, c.width, c.height);
}

async function freezeFrame() {
  const k = typedK();
  if (!k) {
    $('live-status').textContent = 'Give all four numbers of K (fx, fy, cx, cy, in pixels) first.';
    return;
  }
  if (live.busy()) return;
  stopTracking();
  grab();
  const blob = await new Promise((ok) => $('live-grab').toBlob(ok, 'image/png'));
  live.ready = false;
  $('live-track').disabled = true;
  await live.freeze(new Uint8Array(await blob.arrayBuffer()), k, $('live-k-note').textContent);
  $('live-status').textContent = 'Drag a box around the object on the query image above, then estimate; tracking starts from that estimate.';
}

/** app.js tells whether the last run's query was a frozen frame, whose tracker the worker now holds, and,
 * for a full search's run, the tracker's step from its estimate (`restart`). */
export function onEstimate(trackerReady, restart = null) {
  if (live.fullSearch) {
    live.fullSearch = false;
    if (trackerReady && restart) {
      onTracked({ step: restart, overlay: null, fullSearch: true });
    } else {
      // Cancelled: the worker, and its tracker, are gone.
      $('live-status').textContent = 'Tracking stopped: the full estimate was cancelled.';
      stopTracking();
    }
    return;
  }
  live.ready = trackerReady;
  $('live-track').disabled = !trackerReady;
  if (trackerReady) $('live-status').textContent = 'Estimated: press "Track from the estimate" (move the object slowly at first).';
}

/** A run that failed: a full search's failure leaves the tracker lost, searching as before. */
export function onRunFailed(message) {
  if (!live.fullSearch) return;
  live.fullSearch = false;
  $('live-status').textContent = `The full estimate failed (${message}); still searching.`;
  requestAnimationFrame(sendFrame);
}

/** The frame the lost track was last given (still on the grab canvas) estimated in `box`. */
async function fullSearch(box) {
  live.fullSearch = true;
  const status = $('live-status');
  status.dataset.state = 'lost';
  status.textContent = 'LOST for long: estimating every rotation in the box where its colours are…';
  const blob = await new Promise((ok) => $('live-grab').toBlob(ok, 'image/png'));
  const loaded = await live.freeze(new Uint8Array(await blob.arrayBuffer()), typedK(), $('live-k-note').textContent, box.join(','));
  if (!loaded || !live.estimate()) onRunFailed('the frame could not be estimated');
}

function startTracking() {
  const k = typedK();
  if (!live.ready || !k || !video().videoWidth) return;
  live.tracking = true;
  live.lines = [];
  live.answered = [];
  live.t0 = performance.now();
  $('live-track').disabled = true;
  $('live-stop').disabled = false;
  $('live-freeze').disabled = true;
  sendFrame();
}

function stopTracking() {
  if (!live.tracking) return;
  live.tracking = false;
  $('live-stop').disabled = true;
  $('live-track').disabled = !live.ready;
  $('live-freeze').disabled = !video().videoWidth;
  publishRecording();
}

function sendFrame() {
  if (!live.tracking || live.waiting) return;
  const k = typedK();
  const v = video();
  if (!k || !v.videoWidth) {
    stopTracking();
    return;
  }
  const img = grab();
  live.waiting = true;
  live.sent = performance.now();
  live.worker.postMessage({ type: 'track', rgba: img.data, width: img.width, height: img.height, k }, [img.data.buffer]);
}

/** The answer to a frame: drawn, recorded, and the next frame grabbed. */
export function onTracked(m) {
  live.waiting = false;
  if (!live.tracking) return;
  const now = performance.now();
  if (m.error) {
    $('live-status').textContent = `Tracking stopped: ${m.error}`;
    stopTracking();
    return;
  }
  const s = m.step;
  const t = (now - live.t0) / 1000;
  live.answered.push(t);
  while (live.answered.length && live.answered[0] < t - RATE_WINDOW_S) live.answered.shift();
  const rate = live.answered.length > 1 ? (live.answered.length - 1) / (live.answered.at(-1) - live.answered[0]) : 0;
  const latency = now - live.sent;
  live.lines.push({
    time_s: t, grab: live.grabs, rotation: s.relative_rotation, translation: s.translation, loss: s.loss,
    state: s.state.state, why: s.state.why || null, full_search: Boolean(m.fullSearch),
  });
  drawOverlay(m);
  const lost = s.state.state === 'lost';
  const why = { loss_jump: 'the loss jumped', left_picture: 'it left the picture', not_found: 'searching for it', colours: 'it slid off the object' }[s.state.why] || '';
  const status = $('live-status');
  status.dataset.state = lost ? 'lost' : 'tracking';
  status.dataset.rate = rate.toFixed(2);
  status.dataset.frames = String(live.lines.length);
  status.dataset.fullSearches = String(Number(status.dataset.fullSearches || 0) + (m.fullSearch ? 1 : 0));
  // What the user waits for while it is lost (the tracker gives null while tracking): the full estimate
  // over every rotation, unless it is asked for now.
  const wait = s.full_search_in_s !== null && !s.full_search ? ` · a full estimate in ${Math.ceil(s.full_search_in_s)} s` : '';
  status.textContent = `${lost ? `LOST (${why})` : 'tracking'}${m.fullSearch ? (lost ? ' after a full estimate' : ', found again by a full estimate') : ''}${wait}` +
    ` · loss ${s.loss === null ? '–' : s.loss.toFixed(3)}` +
    ` · ${rate.toFixed(1)} tracked frames/s · latency ${latency.toFixed(0)} ms (step ${(s.seconds * 1000).toFixed(0)} ms)`;
  $('live-download').hidden = false;
  if (s.full_search) fullSearch(s.full_search);
  else requestAnimationFrame(sendFrame);
}

function drawOverlay(m) {
  const v = video();
  const c = $('live-overlay');
  c.width = v.videoWidth;
  c.height = v.videoHeight;
  const ctx = c.getContext('2d');
  ctx.clearRect(0, 0, c.width, c.height);
  const lost = m.step.state.state === 'lost';
  if (!lost && m.overlay) {
    const o = m.overlay;
    const layer = new OffscreenCanvas(o.width, o.height);
    layer.getContext('2d').putImageData(new ImageData(new Uint8ClampedArray(o.rgba), o.width, o.height), 0, 0);
    ctx.globalAlpha = Number($('live-opacity').value);
    ctx.drawImage(layer, 0, 0, c.width, c.height);
    ctx.globalAlpha = 1;
  }
  const [origin, ...ends] = m.step.axes;
  ctx.lineWidth = 3;
  ['#e33', '#3c3', '#36f'].forEach((colour, i) => {
    ctx.strokeStyle = lost ? 'rgba(160,160,160,0.6)' : colour;
    ctx.beginPath();
    ctx.moveTo(origin[0], origin[1]);
    ctx.lineTo(ends[i][0], ends[i][1]);
    ctx.stroke();
  });
}

/** Points the download link at the recording as it is: when tracking stops, and when the link is clicked
 * (before the browser follows it), rather than after every frame. */
function publishRecording() {
  const a = $('live-download');
  if (a.href) URL.revokeObjectURL(a.href);
  a.href = URL.createObjectURL(new Blob(live.lines.map((l) => JSON.stringify(l) + '\n'), { type: 'application/x-ndjson' }));
  a.hidden = !live.lines.length;
}

/** Wires the live section; `freeze(png, k, kNote, box)` loads the pair with a frozen frame as the query,
 * `estimate()` estimates it for the tracker the worker holds (false where it cannot start). */
export function setupLive({ worker, freeze, estimate, busy }) {
  Object.assign(live, { worker, freeze, estimate, busy });
  $('live-start').onclick = startCamera;
  $('live-file').onchange = playFile;
  $('live-freeze').onclick = freezeFrame;
  $('live-track').onclick = startTracking;
  $('live-stop').onclick = stopTracking;
  $('live-download').onclick = publishRecording;
  for (const n of ['fx', 'fy', 'cx', 'cy']) $(`live-${n}`).addEventListener('input', onTypedK);
  video().addEventListener('loadedmetadata', showSource);
}
