// One entry of a ZIP file as a Blob, read from the File itself: the central directory at its end names the
// entry, a stored entry is a slice of the File (no copy) and a deflated one is inflated as a stream. This
// is how a Stray Scanner export's rgb.mp4 reaches a <video> element: the video is often larger than the
// pictures wasm reads from a capture, and the browser decodes it anyway, so it never enters wasm memory.
// ZIP64 archives (over 4 GB, or over 65535 entries) are refused: the browser does not open such captures.

const EOCD = 0x06054b50;
const CENTRAL = 0x02014b50;
const LOCAL = 0x04034b50;
/** The end-of-central-directory record (22 bytes) and the longest comment a ZIP may end with. */
const TAIL = 22 + 0xffff;

async function view(file, start, end) {
  return new DataView(await file.slice(start, end).arrayBuffer());
}

/** The central directory's entries: {name, method, packed, offset}. */
async function entries(file) {
  const tailStart = Math.max(0, file.size - TAIL);
  const tail = await view(file, tailStart, file.size);
  let at = -1;
  for (let i = tail.byteLength - 22; i >= 0; i--) {
    if (tail.getUint32(i, true) === EOCD) { at = i; break; }
  }
  if (at < 0) throw new Error(`${file.name} is not a readable ZIP archive (no end of central directory): is the file complete?`);
  const count = tail.getUint16(at + 10, true);
  const size = tail.getUint32(at + 12, true);
  const offset = tail.getUint32(at + 16, true);
  if (count === 0xffff || size === 0xffffffff || offset === 0xffffffff) {
    throw new Error(`${file.name} is a ZIP64 archive, which this page does not read: zip a shorter capture`);
  }
  const dir = await view(file, offset, offset + size);
  const names = new TextDecoder();
  const out = [];
  for (let p = 0; p + 46 <= dir.byteLength && out.length < count; ) {
    if (dir.getUint32(p, true) !== CENTRAL) throw new Error(`${file.name}: its central directory is damaged`);
    const nameLength = dir.getUint16(p + 28, true);
    out.push({
      method: dir.getUint16(p + 10, true),
      packed: dir.getUint32(p + 20, true),
      offset: dir.getUint32(p + 42, true),
      name: names.decode(new Uint8Array(dir.buffer, dir.byteOffset + p + 46, nameLength)),
    });
    p += 46 + nameLength + dir.getUint16(p + 30, true) + dir.getUint16(p + 32, true);
  }
  return out;
}

/** The entry of `file` that `pick` chooses among the names, as a Blob of `type`, or null when `pick`
 * returns none. */
export async function zipEntry(file, pick, type) {
  const all = await entries(file);
  const name = pick(all.map((e) => e.name));
  const e = all.find((x) => x.name === name);
  if (!e) return null;
  const local = await view(file, e.offset, e.offset + 30);
  if (local.getUint32(0, true) !== LOCAL) throw new Error(`${file.name}: the entry ${name} is damaged`);
  const start = e.offset + 30 + local.getUint16(26, true) + local.getUint16(28, true);
  const data = file.slice(start, start + e.packed);
  if (e.method === 0) return new Blob([data], { type });
  if (e.method !== 8) throw new Error(`${file.name}: ${name} is compressed with method ${e.method}; zip it again with deflate or none`);
  const inflated = await new Response(data.stream().pipeThrough(new DecompressionStream('deflate-raw'))).blob();
  return new Blob([inflated], { type });
}
