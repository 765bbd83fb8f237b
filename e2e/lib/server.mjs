// A real `orchesis serve` on port 0 with a temporary data directory, and a small API client.

import { spawn, execFileSync } from 'node:child_process';
import { mkdtempSync, rmSync, readFileSync } from 'node:fs';
import { tmpdir } from 'node:os';
import { join, resolve, dirname } from 'node:path';
import { createHash } from 'node:crypto';
import { fileURLToPath } from 'node:url';

const here = dirname(fileURLToPath(import.meta.url));
export const repo = resolve(here, '..', '..');

/** The orchesis binary: $ORCHESIS_BIN, else the debug build in $CARGO_TARGET_DIR or target/. */
export function binary() {
  if (process.env.ORCHESIS_BIN) return process.env.ORCHESIS_BIN;
  return join(process.env.CARGO_TARGET_DIR || join(repo, 'target'), 'debug', 'orchesis');
}

export function run(args, opts = {}) {
  return execFileSync(binary(), args, { encoding: 'utf8', stdio: ['ignore', 'pipe', 'pipe'], ...opts });
}

/** Starts the server; resolves to { url, token, stop() } once it printed its URL and token. */
export async function startServer(extra = []) {
  const dataDir = mkdtempSync(join(tmpdir(), 'orchesis-e2e-'));
  const child = spawn(binary(), ['serve', '--listen', '127.0.0.1:0', '--data-dir', dataDir, '--min-free-bytes', '0', '--workers', '2', ...extra], {
    env: { ...process.env, ORCHESIS_LOG: process.env.ORCHESIS_LOG || 'warn' },
    stdio: ['ignore', 'pipe', 'pipe'],
  });
  let out = '';
  let err = '';
  const ready = new Promise((resolveReady, reject) => {
    const check = () => {
      const url = out.match(/listening on (http:\/\/[\d.:]+)/);
      const token = err.match(/^\s+(orc_\S+)/m);
      if (url && token) resolveReady({ url: url[1], token: token[1] });
    };
    child.stdout.on('data', (d) => { out += d; check(); });
    child.stderr.on('data', (d) => { err += d; check(); });
    child.on('exit', (code) => reject(new Error(`orchesis serve exited with ${code}:\n${out}\n${err}`)));
    setTimeout(() => reject(new Error(`orchesis serve did not start:\n${out}\n${err}`)), 30000);
  });
  const { url, token } = await ready;
  return {
    url, token, dataDir,
    logs: () => err,
    async stop() {
      child.kill('SIGTERM');
      await new Promise((r) => { if (child.exitCode !== null) r(); else child.on('exit', r); });
      rmSync(dataDir, { recursive: true, force: true });
    },
  };
}

/** A tiny API client with the admin token. */
export function client(server) {
  const auth = { Authorization: `Bearer ${server.token}` };
  const call = async (method, path, body, headers = {}) => {
    const res = await fetch(`${server.url}/api/v1/${path}`, {
      method, headers: { ...auth, ...(body && !(body instanceof Uint8Array) && typeof body !== 'string' ? { 'Content-Type': 'application/json' } : {}), ...headers },
      body: body && !(body instanceof Uint8Array) && typeof body !== 'string' ? JSON.stringify(body) : body,
    });
    const text = await res.text();
    if (!res.ok) throw new Error(`${method} ${path}: ${res.status} ${text}`);
    return text ? JSON.parse(text) : null;
  };
  return {
    get: (p) => call('GET', p),
    post: (p, b) => call('POST', p, b),
    /** PUT a small file as an asset of a take. */
    put: (take, name, bytes, { kind, camera, type = 'application/octet-stream' }) => {
      const q = new URLSearchParams({ kind });
      if (camera) q.set('camera', camera);
      return call('PUT', `takes/${take}/assets/${encodeURIComponent(name)}?${q}`, bytes, {
        'X-Checksum-Sha256': createHash('sha256').update(bytes).digest('hex'), 'Content-Type': type,
      });
    },
    async waitJobs(take, timeoutMs = 120000) {
      const deadline = Date.now() + timeoutMs;
      for (;;) {
        const jobs = await call('GET', `jobs?take=${take}`);
        const bad = jobs.find((j) => ['failed', 'dead', 'cancelled'].includes(j.state));
        if (bad) throw new Error(`job ${bad.kind} ${bad.state}: ${bad.last_error}`);
        if (jobs.length && jobs.every((j) => j.state === 'succeeded')
          && (await call('GET', `motions?take=${take}`)).items.every((m) => m.score_sha256)) return jobs;
        if (Date.now() > deadline) throw new Error(`jobs of ${take} did not finish: ${JSON.stringify(jobs.map((j) => [j.kind, j.state]))}`);
        await new Promise((r) => setTimeout(r, 250));
      }
    },
  };
}

export { readFileSync };
