// Phone captures for the end-to-end test, built here from the bundled sample (no new dependencies):
// - sampleR3d: a Record3D .r3d whose frames 0 and 1 are the sample's reference (1107) and query (79), with
//   camera poses from the ground truth, so the phone's rotation between them is the ground-truth rotation;
// - longR3d: 300 small frames, to time opening;
// - broken: a truncated archive, an archive without metadata, a zip bomb and a picture named .r3d;
// - sampleStray: the same two frames as a zipped Stray Scanner export with exported rgb/ frames, or with
//   only an rgb.mp4 that no browser decodes (its colour then comes from still pictures the user gives);
// - queryPhoto: the query frame as a photo whose EXIF states its 35 mm equivalent focal length (no K).
// The sample's images are 288x288 crops of LM-O's 640x480 frames at whole-pixel offsets, which put them back
// in a 640x480 frame with the LM-O camera's K, as one phone capture with one K.
import { readFileSync } from 'node:fs';
import { decodePng, encodePng } from './png.mjs';
import { zip } from './zip.mjs';

const SAMPLE = new URL('../../www/sample/test/000002/', import.meta.url);
const json = (name) => JSON.parse(readFileSync(new URL(name, SAMPLE), 'utf8'));
const pad = (n) => String(n).padStart(6, '0');
const OBJ = 5;
/** The sample's reference and query images: frames 0 and 1 of the captures. */
const IMAGES = [1107, 79];
const [W, H] = [640, 480];
/** The LM-O camera's principal point, which the crops' principal points are whole-pixel offsets of. */
const PRINCIPAL = [325.2611, 242.04899];

// ---- Rotations -----------------------------------------------------------------------------------------

const rowsOf = (r) => [r.slice(0, 3), r.slice(3, 6), r.slice(6, 9)];
const transpose = (a) => [0, 1, 2].map((i) => a.map((row) => row[i]));
const mul = (a, b) => a.map((row) => [0, 1, 2].map((j) => row.reduce((s, v, k) => s + v * b[k][j], 0)));

/** The unit quaternion [x, y, z, w] of a rotation (rows). */
function quaternion(m) {
  const [[a, b, c], [d, e, f], [g, h, i]] = m;
  const t = a + e + i;
  if (t > 0) {
    const s = 2 * Math.sqrt(t + 1);
    return [(h - f) / s, (c - g) / s, (d - b) / s, s / 4];
  }
  if (a > e && a > i) {
    const s = 2 * Math.sqrt(1 + a - e - i);
    return [s / 4, (b + d) / s, (c + g) / s, (h - f) / s];
  }
  if (e > i) {
    const s = 2 * Math.sqrt(1 + e - a - i);
    return [(b + d) / s, s / 4, (f + h) / s, (c - g) / s];
  }
  const s = 2 * Math.sqrt(1 + i - a - e);
  return [(c + g) / s, (f + h) / s, s / 4, (d - b) / s];
}

/** The camera-to-world pose (world = the object's model frame, metres) of a GT model-to-camera pose, as
 * [qx, qy, qz, qw, tx, ty, tz]; `arkit` turns OpenCV camera axes into ARKit's (y up, z backward). */
function cameraPose({ cam_R_m2c: r, cam_t_m2c: t }, arkit) {
  const rc = transpose(rowsOf(r));
  const position = rc.map((row) => -row.reduce((s, v, k) => s + (v * t[k]) / 1000, 0));
  const axes = arkit ? rc.map(([x, y, z]) => [x, -y, -z]) : rc;
  return [...quaternion(axes), ...position];
}

// ---- The sample's frames in a 640x480 frame ------------------------------------------------------------

/** One sample image in the 640x480 frame: RGB, depth in metres (0 where none), the object's box. */
function sampleFrame(image) {
  const camera = json('scene_camera.json')[image];
  const k = camera.cam_K;
  const [ox, oy] = [PRINCIPAL[0] - k[2], PRINCIPAL[1] - k[5]];
  if (Math.abs(ox - Math.round(ox)) > 1e-6 || Math.abs(oy - Math.round(oy)) > 1e-6) throw new Error(`image ${image} is no whole-pixel crop`);
  const [x0, y0] = [Math.round(ox), Math.round(oy)];
  const rgb = decodePng(readFileSync(new URL(`rgb/${pad(image)}.png`, SAMPLE)));
  const depth = decodePng(readFileSync(new URL(`depth_render/${pad(image)}.png`, SAMPLE)));
  const frameRgb = new Uint8Array(W * H * 3);
  const metres = new Float32Array(W * H);
  for (let y = 0; y < rgb.height; y++) {
    for (let x = 0; x < rgb.width; x++) {
      const [i, o] = [y * rgb.width + x, (y + y0) * W + x + x0];
      for (let c = 0; c < 3; c++) frameRgb[3 * o + c] = rgb.data[3 * i + c];
      metres[o] = (depth.data[i] * camera.depth_scale) / 1000;
    }
  }
  const [bx, by, bw, bh] = json('scene_gt_info.json')[image][instance(image)].bbox_visib;
  return { rgb: frameRgb, metres, box: [bx + x0, by + y0, bw, bh] };
}

const instance = (image) => json('scene_gt.json')[image].findIndex((e) => e.obj_id === OBJ);
const gtPose = (image) => json('scene_gt.json')[image][instance(image)];

/** The sample's ground-truth rotation from the reference camera to the query camera (rows). */
export function sampleRotation() {
  const [r, q] = IMAGES.map((im) => rowsOf(gtPose(im).cam_R_m2c));
  return mul(q, transpose(r));
}

/** fx, fy, cx, cy of the 640x480 frame. */
function sampleK() {
  const k = json('scene_camera.json')[IMAGES[0]].cam_K;
  return [k[0], k[4], ...PRINCIPAL];
}

// ---- Record3D ------------------------------------------------------------------------------------------

/** An LZFSE stream of one uncompressed block ("bvx-", the byte count, the bytes) and the end of stream. */
function lzfse(bytes) {
  const count = Buffer.alloc(4);
  count.writeUInt32LE(bytes.length, 0);
  return Buffer.concat([Buffer.from('bvx-'), count, Buffer.from(bytes), Buffer.from('bvx$')]);
}

/** A .r3d: `frames` of {picture (encoded), metres (Float32Array, depthSize), conf (Uint8Array)}. */
function record3d({ k: [fx, fy, cx, cy], size, depthSize, frames, poses }) {
  const metadata = { K: [fx, 0, 0, 0, fy, 0, cx, cy, 1], w: size[0], h: size[1], dw: depthSize[0], dh: depthSize[1], fps: 60, poses };
  return zip([
    { name: 'metadata', data: Buffer.from(JSON.stringify(metadata)) },
    ...frames.flatMap((f, n) => [
      { name: `rgbd/${n}.jpg`, data: f.picture }, // a PNG: the decoder goes by the content
      { name: `rgbd/${n}.depth`, data: lzfse(new Uint8Array(f.metres.buffer)) },
      { name: `rgbd/${n}.conf`, data: lzfse(f.conf) },
    ]),
  ]);
}

const confidence = (metres) => Uint8Array.from(metres, (z) => (z > 0 ? 2 : 0));

/** The sample as a .r3d (frames 0 and 1), the object's boxes in its frames and the GT rotation (rows). */
export function sampleR3d() {
  const frames = IMAGES.map(sampleFrame);
  const bytes = record3d({
    k: sampleK(),
    size: [W, H],
    depthSize: [W, H],
    frames: frames.map((f) => ({ picture: encodePng({ width: W, height: H, channels: 3, depth: 8, data: f.rgb }), metres: f.metres, conf: confidence(f.metres) })),
    poses: IMAGES.map((im) => cameraPose(gtPose(im), true)),
  });
  return { bytes, boxes: frames.map((f) => f.box.join(',')), rotation: sampleRotation() };
}

/** `count` small frames (64x48 colour ramps, 32x24 depth at 1 m) turning about the vertical. */
export function longR3d(count = 300) {
  const [w, h] = [64, 48];
  const frames = Array.from({ length: count }, (_, n) => {
    const data = Uint8Array.from({ length: w * h * 3 }, (_, i) => [(Math.floor(i / 3) % w) * 4, n % 256, 255 - (n % 256)][i % 3]);
    const metres = new Float32Array(32 * 24).fill(1);
    return { picture: encodePng({ width: w, height: h, channels: 3, depth: 8, data }), metres, conf: confidence(metres) };
  });
  const poses = frames.map((_, n) => {
    const a = (n * Math.PI) / 360; // half a degree a frame
    return [0, Math.sin(a / 2), 0, Math.cos(a / 2), 0, 0, 0];
  });
  return record3d({ k: [50, 50, 31.5, 23.5], size: [w, h], depthSize: [32, 24], frames, poses });
}

/** Captures a user could pick by mistake, each with the words its error must contain. */
export function broken(long) {
  const oneFrame = [{ name: 'rgbd/0.jpg', data: Buffer.from('x') }, { name: 'rgbd/0.depth', data: lzfse(new Uint8Array(4)) }];
  return [
    { name: 'truncated.r3d', what: 'a truncated .r3d', bytes: long.subarray(0, long.length >> 1), pattern: /is not a readable ZIP archive/ },
    { name: 'no-metadata.r3d', what: 'a ZIP that is neither Record3D nor Stray', bytes: zip(oneFrame), pattern: /is neither a Record3D export .* nor a Stray Scanner export/ },
    { name: 'bomb.r3d', what: 'a zip bomb', bytes: zip([{ name: 'metadata', data: Buffer.alloc(8 << 20, 32), deflate: true }, ...oneFrame]), pattern: /refused as a zip bomb/ },
    { name: 'picture.r3d', what: 'a picture named .r3d', bytes: readFileSync(new URL('rgb/000079.png', SAMPLE)), pattern: /is not a readable ZIP archive/ },
  ];
}

// ---- Stray Scanner -------------------------------------------------------------------------------------

/** The sample as a zipped Stray Scanner export in a folder scan/: K for its 1920x1440 video, the frames
 * exported at 640x480 (the same view, a third of the size), depth in millimetres at 256x192; without
 * `exported` frames, an rgb.mp4 of bytes that are no video (deflated, as zip tools store it) and the
 * frames' pictures apart, as the stills a user would give. */
export function sampleStray({ exported = true } = {}) {
  const frames = IMAGES.map(sampleFrame);
  const [fx, fy, cx, cy] = sampleK();
  const up = (c) => 3 * (c + 0.5) - 0.5; // pixel centres at integers in both sizes
  const matrix = `${3 * fx},0,${up(cx)}\n0,${3 * fy},${up(cy)}\n0,0,1\n`;
  const odometry = ['timestamp, frame, x, y, z, qx, qy, qz, qw',
    ...IMAGES.map((im, n) => { const [qx, qy, qz, qw, x, y, z] = cameraPose(gtPose(im), false); return [n / 60, n, x, y, z, qx, qy, qz, qw].join(', '); })].join('\n');
  const [dw, dh] = [256, 192];
  const entries = [
    { name: 'scan/camera_matrix.csv', data: Buffer.from(matrix) },
    { name: 'scan/odometry.csv', data: Buffer.from(odometry) },
  ];
  const pictures = frames.map((f) => encodePng({ width: W, height: H, channels: 3, depth: 8, data: f.rgb }));
  if (!exported) entries.push({ name: 'scan/rgb.mp4', data: Buffer.alloc(4096, 'not a video '), deflate: true });
  frames.forEach((f, n) => {
    // Depth at 256x192, each pixel the 640x480 one its centre falls on.
    const mm = Uint16Array.from({ length: dw * dh }, (_, i) => {
      const [x, y] = [Math.floor((((i % dw) + 0.5) * W) / dw), Math.floor(((Math.floor(i / dw) + 0.5) * H) / dh)];
      return Math.round(f.metres[y * W + x] * 1000);
    });
    const conf = Uint8Array.from(mm, (z) => (z > 0 ? 2 : 0));
    if (exported) entries.push({ name: `scan/rgb/${pad(n)}.png`, data: pictures[n] });
    entries.push(
      { name: `scan/depth/${pad(n)}.png`, data: encodePng({ width: dw, height: dh, channels: 1, depth: 16, data: mm }) },
      { name: `scan/confidence/${pad(n)}.png`, data: encodePng({ width: dw, height: dh, channels: 1, depth: 8, data: conf }) },
    );
  });
  return { bytes: zip(entries), boxes: frames.map((f) => f.box.join(',')), rotation: sampleRotation(), pictures };
}

// ---- A photo with EXIF ---------------------------------------------------------------------------------

/** A little-endian EXIF block whose EXIF sub-IFD holds one tag: FocalLengthIn35mmFilm = `mm`. */
function exifFocal35(mm) {
  const b = Buffer.alloc(8 + 18 + 18);
  b.write('II*\0', 0, 'latin1');
  b.writeUInt32LE(8, 4); // IFD0 at 8: one entry, the EXIF IFD's offset (LONG) at 26
  b.writeUInt16LE(1, 8);
  b.writeUInt16LE(0x8769, 10);
  b.writeUInt16LE(4, 12);
  b.writeUInt32LE(1, 14);
  b.writeUInt32LE(26, 18);
  b.writeUInt32LE(0, 22);
  b.writeUInt16LE(1, 26); // the EXIF IFD: one SHORT
  b.writeUInt16LE(0xa405, 28);
  b.writeUInt16LE(3, 30);
  b.writeUInt32LE(1, 32);
  b.writeUInt16LE(mm, 36);
  b.writeUInt32LE(0, 40);
  return b;
}

/** The query frame as a photo without K: its EXIF's 35 mm equivalent is the sample camera's fx on the
 * 640x480 diagonal, rounded to a millimetre as cameras write it. */
export function queryPhoto() {
  const mm = Math.round((sampleK()[0] * 43.266615) / Math.hypot(W, H));
  const { rgb } = sampleFrame(IMAGES[1]);
  return { bytes: encodePng({ width: W, height: H, channels: 3, depth: 8, data: rgb, exif: exifFocal35(mm) }), mm };
}
