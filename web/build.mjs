// Bundles web/src into web/dist (committed; embedded in the binary by src/api/dashboard.rs).
//   node build.mjs           rebuild dist/
//   node build.mjs --check   rebuild into a temp dir and fail if dist/ differs (dist/ is stale)
import { build } from 'esbuild';
import { copyFileSync, mkdirSync, mkdtempSync, readdirSync, readFileSync, rmSync } from 'node:fs';
import { tmpdir } from 'node:os';
import { join } from 'node:path';

const check = process.argv.includes('--check');
const dist = new URL('./dist/', import.meta.url).pathname;
const out = check ? mkdtempSync(join(tmpdir(), 'gearuq-web-')) + '/' : dist;
rmSync(out, { recursive: true, force: true });
mkdirSync(out, { recursive: true });

await build({
  entryPoints: { app: 'src/app.ts' },
  bundle: true,
  minify: true,
  format: 'iife',
  target: ['es2020', 'chrome100', 'firefox100', 'safari15'],
  outdir: out,
  legalComments: 'eof',
  logLevel: check ? 'warning' : 'info',
});
copyFileSync('src/index.html', `${out}index.html`);
copyFileSync('src/favicon.svg', `${out}favicon.svg`);

if (check) {
  const names = (d) => readdirSync(d).sort();
  const stale = [...new Set([...names(out), ...names(dist)])].filter((f) => {
    try {
      return !readFileSync(`${out}${f}`).equals(readFileSync(`${dist}${f}`));
    } catch {
      return true;
    }
  });
  rmSync(out, { recursive: true, force: true });
  if (stale.length) {
    console.error(`web/dist is stale (${stale.join(', ')}): run \`cd web && npm ci && npm run build\` and commit dist/`);
    process.exit(1);
  }
  console.log('web/dist matches web/src');
}
