// A static file server for www/ on 127.0.0.1 only (the web app and its end-to-end test).
// Usage: node tests/serve.mjs [port]   (default 8080; 0 picks a free port)
import { createServer } from 'node:http';
import { readFile } from 'node:fs/promises';
import { extname, join, normalize, resolve } from 'node:path';
import { fileURLToPath } from 'node:url';

const ROOT = resolve(fileURLToPath(new URL('../www/', import.meta.url)));
const TYPES = {
  '.html': 'text/html; charset=utf-8', '.js': 'text/javascript', '.mjs': 'text/javascript', '.css': 'text/css',
  '.json': 'application/json', '.wasm': 'application/wasm', '.png': 'image/png', '.onnx': 'application/octet-stream',
  '.md': 'text/plain; charset=utf-8',
};

/** Bytes written at a time when the responses are paced. */
const CHUNK = 64 * 1024;

/** Serves www/ and resolves to the listening server; `server.requests` lists the paths asked for (with
 * their query), in order.
 * Options (for the end-to-end test): `bytesPerSecond` paces every response's body as a connection of that
 * speed would (0: as fast as it goes); `files` maps a path to the bytes served instead of the file's. */
export function serve(port = 8080, { bytesPerSecond = 0, files = {} } = {}) {
  const requests = [];
  const server = createServer(async (req, res) => {
    const url = new URL(req.url, 'http://127.0.0.1');
    const path = decodeURIComponent(url.pathname);
    requests.push(path + url.search);
    const file = normalize(join(ROOT, path.endsWith('/') ? `${path}index.html` : path));
    if (!file.startsWith(ROOT)) {
      res.writeHead(403).end('outside www/');
      return;
    }
    let body;
    try {
      body = path in files ? Buffer.from(files[path]) : await readFile(file);
    } catch {
      res.writeHead(404).end(`${path} not found`);
      return;
    }
    res.writeHead(200, {
      'content-type': TYPES[extname(file)] || 'application/octet-stream', 'content-length': body.length, 'cache-control': 'no-store',
    });
    if (!bytesPerSecond) {
      res.end(body);
      return;
    }
    const t0 = Date.now();
    for (let at = 0; at < body.length && !res.destroyed; at += CHUNK) {
      const due = t0 + (1000 * at) / bytesPerSecond - Date.now();
      if (due > 0) await new Promise((ok) => setTimeout(ok, due));
      res.write(body.subarray(at, at + CHUNK));
    }
    res.end();
  });
  server.requests = requests;
  return new Promise((ok) => server.listen(port, '127.0.0.1', () => ok(server)));
}

if (process.argv[1] === fileURLToPath(import.meta.url)) {
  const server = await serve(Number(process.argv[2] ?? 8080));
  console.log(`refpose web app: http://127.0.0.1:${server.address().port}/`);
}
