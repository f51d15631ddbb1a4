// Builds the web app's pages into dist/: the crowd task (task.html, task.js: one bundle of
// three.js, urdf-loader and src/, no CDN at run time; task.css) and the PbD+A editor
// (editor.html, editor.js, editor.css; the same modules). Run by `make web` after `npm ci`.
import { build } from 'esbuild';
import { copyFile, mkdir, rm } from 'node:fs/promises';
import { dirname, join } from 'node:path';
import { fileURLToPath } from 'node:url';

const here = dirname(fileURLToPath(import.meta.url));
const dist = join(here, 'dist');

await rm(dist, { recursive: true, force: true });
await mkdir(dist, { recursive: true });
const bundle = (entry, out) =>
  build({
    entryPoints: [join(here, entry)],
    outfile: join(dist, out),
    bundle: true,
    format: 'esm',
    target: ['es2022'],
    minify: true,
    sourcemap: true,
    legalComments: 'linked',
    logLevel: 'warning',
  });
await Promise.all([bundle('src/main.js', 'task.js'), bundle('src/editor.js', 'editor.js')]);
await copyFile(join(here, 'pages/task.html'), join(dist, 'task.html'));
await copyFile(join(here, 'src/task.css'), join(dist, 'task.css'));
await copyFile(join(here, 'pages/favicon.svg'), join(dist, 'favicon.svg'));
await copyFile(join(here, 'pages/editor.html'), join(dist, 'editor.html'));
await copyFile(join(here, 'src/editor.css'), join(dist, 'editor.css'));
console.log(`built ${dist}`);
