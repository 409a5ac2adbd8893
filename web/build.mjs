// Bundles web/src into web/dist: index.html, app.js, app.css (minified).
// The output is committed and must be byte-for-byte reproducible: CI runs
// `npm ci && npm run build` and fails on `git diff --exit-code web/dist`.
// So: pinned versions (package-lock.json), no timestamps, no source maps,
// no absolute paths in the output.
import * as esbuild from 'esbuild';
import { watchFile } from 'node:fs';
import { copyFile, mkdir, readFile } from 'node:fs/promises';
import { dirname, join } from 'node:path';
import { fileURLToPath } from 'node:url';

const here = dirname(fileURLToPath(import.meta.url));
const dist = join(here, 'dist');
const watch = process.argv.includes('--watch');

// uPlot's MIT licence asks for its notice in copies: keep it at the top of the bundle.
const uplotLicense = (await readFile(join(here, 'node_modules/uplot/LICENSE'), 'utf8')).trim();
const banner = `/*! smagrip dashboard. Bundles uPlot (https://github.com/leeoniya/uPlot):\n${uplotLicense.replaceAll('*/', '* /')}\n*/`;

const common = {
  bundle: true,
  minify: true,
  target: ['es2021', 'chrome100', 'firefox100', 'safari15'],
  legalComments: 'none',
  logLevel: 'info',
  absWorkingDir: here,
};

// main.ts imports app.css (which imports uPlot's): esbuild writes it beside app.js.
const options = {
  ...common,
  entryPoints: ['src/main.ts'],
  outfile: 'dist/app.js',
  format: 'iife',
  banner: { js: banner },
};

await mkdir(dist, { recursive: true });
await copyFile(join(here, 'src/index.html'), join(dist, 'index.html'));
if (watch) {
  const context = await esbuild.context(options);
  await context.watch();
  watchFile(join(here, 'src/index.html'), { interval: 500 }, () =>
    copyFile(join(here, 'src/index.html'), join(dist, 'index.html')).catch((e) => console.error(e)),
  );
  console.log('watching web/src; serve it with `smagrip serve --web-dir web/dist` and reload the page');
} else {
  await esbuild.build(options);
}
