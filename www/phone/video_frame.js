// A frame of a capture's video as PNG bytes, decoded by the browser itself: a Stray Scanner export keeps
// its colour only in rgb.mp4. The video is seeked to the middle of the frame's display interval (the frame
// rate from the video's duration and its number of frames) and drawn to a canvas. Where the browser cannot
// decode the video (Stray records HEVC, which Chromium often cannot play), the error says so and what to do.

/** How long a video may take to show its first frame or to seek. */
const TIMEOUT_MS = 20_000;

/** Resolves on `event`, rejects on the video's error or after the timeout. */
function once(video, event, what) {
  return new Promise((resolve, reject) => {
    const done = (f) => (e) => { clearTimeout(timer); video.removeEventListener(event, ok); video.removeEventListener('error', bad); f(e); };
    const ok = done(resolve);
    const bad = done(() => reject(new Error(video.error ? (video.error.message || `media error ${video.error.code}`) : 'unknown media error')));
    const timer = setTimeout(done(() => reject(new Error(`${what} took more than ${TIMEOUT_MS / 1000} s`))), TIMEOUT_MS);
    video.addEventListener(event, ok);
    video.addEventListener('error', bad);
  });
}

/** Frame `n` of the video `blob`, which holds `count` frames, as PNG bytes. */
export async function videoFrame(blob, n, count) {
  const video = document.createElement('video');
  video.muted = true;
  video.preload = 'auto';
  const url = URL.createObjectURL(blob);
  try {
    video.src = url;
    try {
      await once(video, 'loadeddata', 'decoding its first frame');
      if (!video.videoWidth || !Number.isFinite(video.duration) || video.duration <= 0) throw new Error('no picture');
      video.currentTime = Math.min(video.duration, ((n + 0.5) * video.duration) / count);
      await once(video, 'seeked', `seeking to frame ${n}`);
    } catch (err) {
      throw new Error(`this browser cannot decode the capture's rgb.mp4 (${err.message}): Stray Scanner records ` +
        'HEVC, which many browsers cannot play. Choose a picture of the frame below instead (for example ' +
        `ffmpeg -i rgb.mp4 -vf "select=eq(n\\,${n})" -frames:v 1 ${String(n).padStart(6, '0')}.png), or zip the ` +
        'export with its frames as rgb/000123.jpg.');
    }
    const canvas = document.createElement('canvas');
    canvas.width = video.videoWidth;
    canvas.height = video.videoHeight;
    canvas.getContext('2d').drawImage(video, 0, 0);
    const png = await new Promise((resolve) => canvas.toBlob(resolve, 'image/png'));
    return new Uint8Array(await png.arrayBuffer());
  } finally {
    URL.revokeObjectURL(url);
    video.removeAttribute('src');
    video.load();
  }
}
