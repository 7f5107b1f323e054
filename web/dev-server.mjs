// Front-end development without rebuilding the binary: serves web/dist (rebuild with `npm run build`) and
// examples/, and forwards everything else to a running `gearuq serve`.
//
//   node dev-server.mjs [http://127.0.0.1:8080] [port 5173]
import http from 'node:http';
import { readFileSync, readdirSync } from 'node:fs';

const upstream = new URL(process.argv[2] || 'http://127.0.0.1:8080');
const port = Number(process.argv[3] || 5173);
const dist = new URL('./dist/', import.meta.url);
const examples = new URL('../examples/', import.meta.url);
const types = { js: 'text/javascript', css: 'text/css', svg: 'image/svg+xml', html: 'text/html' };

http
  .createServer((req, res) => {
    const path = new URL(req.url, 'http://x').pathname;
    try {
      if (path === '/') {
        res.writeHead(200, { 'Content-Type': types.html });
        return res.end(readFileSync(new URL('index.html', dist), 'utf8').replaceAll('{{v}}', String(Date.now())));
      }
      if (path === '/assets/examples.json') {
        const list = readdirSync(examples)
          .filter((f) => f.endsWith('.json'))
          .map((f) => ({ name: f.slice(0, -5), text: readFileSync(new URL(f, examples), 'utf8') }));
        res.writeHead(200, { 'Content-Type': 'application/json' });
        return res.end(JSON.stringify({ examples: list }));
      }
      if (path.startsWith('/assets/')) {
        const file = path.slice('/assets/'.length);
        const body = readFileSync(new URL(file, dist));
        res.writeHead(200, { 'Content-Type': types[file.split('.').pop()] ?? 'application/octet-stream' });
        return res.end(body);
      }
    } catch {
      res.writeHead(404);
      return res.end();
    }
    const fwd = http.request(
      { host: upstream.hostname, port: upstream.port, path: req.url, method: req.method, headers: req.headers },
      (up) => {
        res.writeHead(up.statusCode, up.headers);
        up.pipe(res);
      },
    );
    fwd.on('error', () => {
      res.writeHead(502);
      res.end();
    });
    req.pipe(fwd);
  })
  .listen(port, '127.0.0.1', () => console.log(`dashboard dev server on http://127.0.0.1:${port} -> ${upstream}`));
