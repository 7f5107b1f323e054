// Bundles web/src into web/dist (committed; embedded in the binary by src/api/dashboard.rs).
import { build } from 'esbuild';
import { copyFileSync, mkdirSync, rmSync } from 'node:fs';

const dist = new URL('./dist/', import.meta.url).pathname;
rmSync(dist, { recursive: true, force: true });
mkdirSync(dist, { recursive: true });

await build({
  entryPoints: { app: 'src/app.ts' },
  bundle: true,
  minify: true,
  format: 'iife',
  target: ['es2020', 'chrome100', 'firefox100', 'safari15'],
  outdir: dist,
  legalComments: 'eof',
  logLevel: 'info',
});
copyFileSync('src/index.html', `${dist}index.html`);
copyFileSync('src/favicon.svg', `${dist}favicon.svg`);
