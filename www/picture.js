// Pictures as the page's decoder reads them: PNG or JPEG. A picture of another format that the browser
// itself reads (WebP, AVIF or GIF; HEIC in Safari, the format an iPhone keeps its photos in) is drawn again
// as PNG, upright; one it cannot read goes on as it is, and the decoder says what it is.

/** Pictures larger than this a side are left to the decoder, which refuses them with what to do (its twin:
 * MAX_SIDE in crate/capture/decode.rs). */
const MAX_SIDE = 8192;

const isPngOrJpeg = (b) => (b[0] === 0x89 && b[1] === 0x50 && b[2] === 0x4e && b[3] === 0x47) || (b[0] === 0xff && b[1] === 0xd8);

/** Why a redrawn query needs its K given. */
export const REDRAWN_WITHOUT_K = 'the query picture is neither JPEG nor PNG, so the browser drew it again for refpose, '
  + 'which leaves its EXIF focal length behind: give its K (fx, fy, cx, cy in pixels), or save it as JPEG';

/** `bytes` in a format the decoder reads: {bytes, redrawn}; redrawn pictures lost their EXIF (so a query's
 * K cannot come from it). */
export async function decodable(bytes) {
  if (isPngOrJpeg(bytes)) return { bytes, redrawn: false };
  const bitmap = await createImageBitmap(new Blob([bytes]), { imageOrientation: 'from-image' }).catch(() => null);
  if (!bitmap) return { bytes, redrawn: false };
  try {
    if (Math.max(bitmap.width, bitmap.height) > MAX_SIDE) return { bytes, redrawn: false };
    const canvas = new OffscreenCanvas(bitmap.width, bitmap.height);
    canvas.getContext('2d').drawImage(bitmap, 0, 0);
    const png = await canvas.convertToBlob({ type: 'image/png' });
    return { bytes: new Uint8Array(await png.arrayBuffer()), redrawn: true };
  } finally {
    bitmap.close();
  }
}
