// A small PNG codec for the end-to-end test's fixtures: decodes the bundled sample's images (8-bit RGB,
// 16-bit grey; non-interlaced, the five row filters) and encodes the frames of the captures built from them
// (and a photo with EXIF).
import { deflateSync, inflateSync } from 'node:zlib';
import { crc32 } from './zip.mjs';

const SIGNATURE = Buffer.from([0x89, 0x50, 0x4e, 0x47, 0x0d, 0x0a, 0x1a, 0x0a]);
const CHANNELS = { 0: 1, 2: 3, 4: 2, 6: 4 };

const paeth = (a, b, c) => {
  const p = a + b - c;
  const [pa, pb, pc] = [Math.abs(p - a), Math.abs(p - b), Math.abs(p - c)];
  return pa <= pb && pa <= pc ? a : pb <= pc ? b : c;
};

/** {width, height, channels, depth (bits), data}: data holds the samples row-major (16-bit ones as numbers). */
export function decodePng(bytes) {
  const b = Buffer.from(bytes);
  if (!b.subarray(0, 8).equals(SIGNATURE)) throw new Error('not a PNG');
  let header = null;
  const idat = [];
  for (let p = 8; p < b.length;) {
    const length = b.readUInt32BE(p);
    const type = b.toString('latin1', p + 4, p + 8);
    const body = b.subarray(p + 8, p + 8 + length);
    if (type === 'IHDR') header = { width: body.readUInt32BE(0), height: body.readUInt32BE(4), depth: body[8], colour: body[9], interlace: body[12] };
    else if (type === 'IDAT') idat.push(body);
    else if (type === 'IEND') break;
    p += 12 + length;
  }
  const { width, height, depth, colour, interlace } = header;
  const channels = CHANNELS[colour];
  if (!channels || ![8, 16].includes(depth) || interlace) throw new Error(`unsupported PNG: colour ${colour}, ${depth} bits, interlace ${interlace}`);
  const bpp = (channels * depth) / 8;
  const stride = width * bpp;
  const filtered = inflateSync(Buffer.concat(idat));
  const raw = Buffer.alloc(stride * height);
  for (let y = 0; y < height; y++) {
    const filter = filtered[y * (stride + 1)];
    const src = filtered.subarray(y * (stride + 1) + 1, (y + 1) * (stride + 1));
    const row = raw.subarray(y * stride, (y + 1) * stride);
    const up = y > 0 ? raw.subarray((y - 1) * stride, y * stride) : Buffer.alloc(stride);
    for (let i = 0; i < stride; i++) {
      const a = i >= bpp ? row[i - bpp] : 0;
      const c = i >= bpp ? up[i - bpp] : 0;
      const predictor = [0, a, up[i], (a + up[i]) >> 1, paeth(a, up[i], c)][filter];
      row[i] = (src[i] + predictor) & 0xff;
    }
  }
  const data = depth === 16
    ? Uint16Array.from({ length: width * height * channels }, (_, i) => raw.readUInt16BE(2 * i))
    : new Uint8Array(raw);
  return { width, height, channels, depth, data };
}

function chunk(type, body) {
  const head = Buffer.alloc(8);
  head.writeUInt32BE(body.length, 0);
  head.write(type, 4, 'latin1');
  const crc = Buffer.alloc(4);
  crc.writeUInt32BE(crc32(Buffer.concat([head.subarray(4), body])), 0);
  return Buffer.concat([head, body, crc]);
}

/** A PNG of `channels` (1 grey, 3 RGB) samples of `depth` bits (8 or 16) per pixel, row-major in `data`,
 * with an eXIf chunk where `exif` (a TIFF-structured EXIF block) is given. */
export function encodePng({ width, height, channels, depth, data, exif }) {
  const bpp = (channels * depth) / 8;
  const stride = width * bpp;
  const rows = Buffer.alloc((stride + 1) * height); // filter 0 (none) on every row
  for (let y = 0; y < height; y++) {
    for (let i = 0; i < width * channels; i++) {
      const v = data[y * width * channels + i];
      const at = y * (stride + 1) + 1 + (i * depth) / 8;
      if (depth === 16) rows.writeUInt16BE(v, at);
      else rows[at] = v;
    }
  }
  const ihdr = Buffer.alloc(13);
  ihdr.writeUInt32BE(width, 0);
  ihdr.writeUInt32BE(height, 4);
  ihdr[8] = depth;
  ihdr[9] = { 1: 0, 3: 2 }[channels];
  return Buffer.concat([SIGNATURE, chunk('IHDR', ihdr), ...(exif ? [chunk('eXIf', exif)] : []), chunk('IDAT', deflateSync(rows)),
    chunk('IEND', Buffer.alloc(0))]);
}
