// The result drawn, so that a person can look rather than read: the estimate over the whole query picture
// with the object's axes; the top hypotheses as thumbnails (a click draws that one over the query); the
// refinement's loss, evaluation by evaluation; and the 2.5D mesh from a camera that orbits it as the user
// drags (mouse or touch), the query camera of the estimate marked. The pictures come from the worker.

import { ask } from '../ask.js';

const $ = (id) => document.getElementById(id);
const AXIS_COLOURS = ['#e22', '#1b1', '#23f']; // x, y, z
const ORBIT_SIZE = 320;
/** Degrees the orbit turns per display pixel dragged. */
const ORBIT_DEG_PER_PX = 0.5;

const view = {
  full: null, // the whole query picture {width, height, rgba}
  summary: null,
  chosen: 0, // the hypothesis drawn over the query: -1 the final estimate, else its index in top_k
  orbit: { yaw: 0, pitch: 0, drag: null, busy: false, again: false },
};

/** A render ({width, height, rgba}, alpha = coverage) blended over a picture of its size where it covers
 * it, `weight` its share. */
/**
 * A render's agreement with the query, group by group (MS-SSIM, 1 is identical): its colours, and its
 * semantic map (the object's parts) when the maps are on. High colours with low parts is what a flip
 * looks like. The photo's is the correlation of its colours with the query as photographed, under the
 * render alone (no query mask decides it; 1 is identical up to exposure).
 */
export function agreementText({ rgb, semantic, photo }) {
  return `agreement: colours ${rgb.toFixed(3)}${semantic === null ? '' : `, parts ${semantic.toFixed(3)}`}, photo ${photo.toFixed(3)}`;
}

export function overlay(picture, render, weight = 0.6) {
  const out = new Uint8ClampedArray(picture.rgba);
  for (let i = 0; i < out.length; i += 4) {
    if (render.rgba[i + 3] > 0) {
      for (let c = 0; c < 3; c++) out[i + c] = Math.round((1 - weight) * picture.rgba[i + c] + weight * render.rgba[i + c]);
    }
  }
  return { ...picture, rgba: out };
}

/** The query with the mesh blended over it where it covers it, and the object's axes. */
function drawFull(d, label) {
  const c = $('c-full');
  c.width = d.width;
  c.height = d.height;
  const ctx = c.getContext('2d');
  ctx.putImageData(new ImageData(overlay(view.full, d, 0.55).rgba, d.width, d.height), 0, 0);
  const [ox, oy] = d.axes;
  ctx.lineWidth = Math.max(2, d.width / 240);
  for (let a = 0; a < 3; a++) {
    ctx.strokeStyle = AXIS_COLOURS[a];
    ctx.beginPath();
    ctx.moveTo(ox, oy);
    ctx.lineTo(d.axes[2 + 2 * a], d.axes[3 + 2 * a]);
    ctx.stroke();
  }
  $('full-caption').textContent = `${label} over the whole query, with the object's axes (x red, y green, z blue)`;
  $('c-full').dataset.covered = String(d.rgba.reduce((n, v, i) => n + (i % 4 === 3 && v > 0), 0));
}

/** The refinement's loss per evaluation, the lowest marked. */
function drawLoss(losses) {
  const fig = $('c-loss').closest('figure');
  fig.hidden = !losses.length;
  if (!losses.length) return;
  const c = $('c-loss');
  const ctx = c.getContext('2d');
  const [w, h, pad] = [c.width, c.height, 24];
  ctx.fillStyle = '#fff';
  ctx.fillRect(0, 0, w, h);
  const [lo, hi] = [Math.min(...losses), Math.max(...losses)];
  const x = (i) => pad + ((w - 2 * pad) * i) / Math.max(1, losses.length - 1);
  const y = (v) => h - pad - ((h - 2 * pad) * (v - lo)) / Math.max(1e-9, hi - lo);
  ctx.strokeStyle = '#888';
  ctx.strokeRect(pad, pad, w - 2 * pad, h - 2 * pad);
  ctx.strokeStyle = '#06c';
  ctx.lineWidth = 2;
  ctx.beginPath();
  losses.forEach((v, i) => (i ? ctx.lineTo(x(i), y(v)) : ctx.moveTo(x(i), y(v))));
  ctx.stroke();
  const best = losses.indexOf(lo);
  ctx.fillStyle = '#c00';
  ctx.beginPath();
  ctx.arc(x(best), y(lo), 4, 0, 2 * Math.PI);
  ctx.fill();
  ctx.fillStyle = '#333';
  ctx.font = '11px sans-serif';
  ctx.fillText(hi.toFixed(4), 2, pad - 6);
  ctx.fillText(`${lo.toFixed(4)} (lowest, evaluation ${best + 1} of ${losses.length})`, pad, h - 6);
  c.dataset.points = String(losses.length);
}

/** A thumbnail per hypothesis: its render over the query crop; a click draws it over the whole query. */
function drawThumbs(summary, pictures) {
  const box = $('thumbs');
  box.replaceChildren(...summary.top_k.map((hyp, i) => {
    const r = pictures.hypotheses[i];
    const c = document.createElement('canvas');
    c.width = r.width;
    c.height = r.height;
    c.getContext('2d').putImageData(new ImageData(overlay(pictures.query, r).rgba, r.width, r.height), 0, 0);
    const b = document.createElement('button');
    b.type = 'button';
    b.className = 'thumb';
    b.dataset.index = String(i);
    const caption = document.createElement('span');
    caption.textContent = `${i + 1}: ${hyp.relative_rotation.angle_deg.toFixed(1)}° turn, loss ${hyp.loss.toFixed(4)}; ` +
      agreementText(hyp.agreement);
    b.append(c, caption);
    b.onclick = () => choose(i);
    return b;
  }));
}

/** Draws hypothesis `i` of the search over the whole query. */
async function choose(i) {
  const hyp = view.summary.top_k[i];
  try {
    const d = await ask('draw', { pose: hyp.mesh_pose });
    drawFull(d, `Hypothesis ${i + 1} of the search (loss ${hyp.loss.toFixed(4)}, ${agreementText(hyp.agreement)}; before refinement)`);
    view.chosen = i;
    for (const t of $('thumbs').children) t.classList.toggle('chosen', Number(t.dataset.index) === i);
    $('c-full').dataset.chosen = String(i);
  } catch (err) {
    $('full-caption').textContent = `Cannot draw hypothesis ${i + 1}: ${err.message}`;
  }
}

/** Asks for the orbit view at the current turn; turns asked for meanwhile are drawn once it is back. */
async function drawOrbit() {
  const o = view.orbit;
  if (!view.summary) return;
  if (o.busy) {
    o.again = true;
    return;
  }
  o.busy = true;
  try {
    const v = await ask('orbit', { yaw: o.yaw, pitch: o.pitch, size: ORBIT_SIZE, pose: view.summary.mesh_pose });
    const c = $('c-orbit');
    c.width = c.height = v.size;
    const ctx = c.getContext('2d');
    const img = new ImageData(v.size, v.size);
    for (let p = 0; p < img.data.length; p += 4) {
      const on = v.rgba[p + 3] > 0;
      img.data[p] = on ? v.rgba[p] : 240;
      img.data[p + 1] = on ? v.rgba[p + 1] : 240;
      img.data[p + 2] = on ? v.rgba[p + 2] : 240;
      img.data[p + 3] = 255;
    }
    ctx.putImageData(img, 0, 0);
    const [cu, cv, depth, ou, ov] = v.marks;
    if (depth > 0) {
      // The query camera, and its line of sight to the object.
      ctx.strokeStyle = ctx.fillStyle = '#c00';
      ctx.setLineDash([4, 4]);
      ctx.beginPath();
      ctx.moveTo(cu, cv);
      ctx.lineTo(ou, ov);
      ctx.stroke();
      ctx.setLineDash([]);
      ctx.beginPath();
      ctx.moveTo(cu, cv - 7); ctx.lineTo(cu + 7, cv); ctx.lineTo(cu, cv + 7); ctx.lineTo(cu - 7, cv);
      ctx.fill();
    }
    c.dataset.turn = `${o.yaw.toFixed(0)},${o.pitch.toFixed(0)}`;
    c.dataset.covered = String(v.rgba.reduce((n, x, i) => n + (i % 4 === 3 && x > 0), 0));
  } catch (err) {
    $('orbit-caption').textContent = `Cannot draw the mesh: ${err.message}`;
  } finally {
    o.busy = false;
    if (o.again) {
      o.again = false;
      drawOrbit();
    }
  }
}

/** After a run: every drawing of its result. */
export function showDrawn({ summary, pictures }) {
  view.full = pictures.full;
  view.summary = summary;
  view.chosen = -1;
  delete $('c-full').dataset.chosen;
  drawFull(pictures.drawn, 'The estimate');
  drawLoss(summary.refine_losses);
  drawThumbs(summary, pictures);
  Object.assign(view.orbit, { yaw: 0, pitch: 0 });
  drawOrbit();
}

export function setupDrawn() {
  const c = $('c-orbit');
  const o = view.orbit;
  c.addEventListener('pointerdown', (e) => {
    if (!e.isPrimary) return;
    e.preventDefault();
    c.setPointerCapture(e.pointerId);
    o.drag = { pointer: e.pointerId, x: e.clientX, y: e.clientY };
  });
  c.addEventListener('pointermove', (e) => {
    if (!o.drag || e.pointerId !== o.drag.pointer) return;
    o.yaw += (e.clientX - o.drag.x) * ORBIT_DEG_PER_PX;
    o.pitch = Math.max(-89, Math.min(89, o.pitch - (e.clientY - o.drag.y) * ORBIT_DEG_PER_PX));
    Object.assign(o.drag, { x: e.clientX, y: e.clientY });
    drawOrbit();
  });
  const end = (e) => { if (o.drag && e.pointerId === o.drag.pointer) o.drag = null; };
  c.addEventListener('pointerup', end);
  c.addEventListener('pointercancel', end);
}
