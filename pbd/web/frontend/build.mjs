// Builds the worker app into dist/: task.html, task.js (one bundle of three.js, urdf-loader and
// src/, no CDN at run time), task.css. Run by `make web` after `npm ci`.
import { build } from 'esbuild';
import { copyFile, mkdir, rm } from 'node:fs/promises';
import { dirname, join } from 'node:path';
import { fileURLToPath } from 'node:url';

const here = dirname(fileURLToPath(import.meta.url));
const dist = join(here, 'dist');

await rm(dist, { recursive: true, force: true });
await mkdir(dist, { recursive: true });
await build({
  entryPoints: [join(here, 'src/main.js')],
  outfile: join(dist, 'task.js'),
  bundle: true,
  format: 'esm',
  target: ['es2022'],
  minify: true,
  sourcemap: true,
  legalComments: 'linked',
  logLevel: 'warning',
});
await copyFile(join(here, 'pages/task.html'), join(dist, 'task.html'));
await copyFile(join(here, 'src/task.css'), join(dist, 'task.css'));
await copyFile(join(here, 'pages/favicon.svg'), join(dist, 'favicon.svg'));
console.log(`built ${dist}`);
