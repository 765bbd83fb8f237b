// The API client: bearer token from localStorage, JSON and problem+json answers, blobs.

const TOKEN_KEY = 'orchesis.token';
export const API = '/api/v1';

export function token() { return localStorage.getItem(TOKEN_KEY) || ''; }
export function setToken(t) {
  if (t) localStorage.setItem(TOKEN_KEY, t); else localStorage.removeItem(TOKEN_KEY);
}
export function authHeaders() {
  const t = token();
  return t ? { Authorization: `Bearer ${t}` } : {};
}

/** An error answer of the API (RFC 9457 problem: code, detail, errors, position, expected). */
export class ApiError extends Error {
  constructor(status, problem) {
    super(problem.detail || problem.title || `HTTP ${status}`);
    this.status = status;
    Object.assign(this, problem);
  }
}

async function check(res) {
  if (res.ok) return res;
  let problem = {};
  try { problem = await res.json(); } catch { problem = { detail: `${res.status} ${res.statusText}` }; }
  throw new ApiError(res.status, problem);
}

/** fetch with the token; `path` is absolute or relative to /api/v1. */
export async function request(path, opts = {}) {
  const url = path.startsWith('/') ? path : `${API}/${path}`;
  const headers = { ...authHeaders(), ...(opts.headers || {}) };
  let body = opts.body;
  if (body !== undefined && !(body instanceof Blob) && typeof body !== 'string') {
    body = JSON.stringify(body);
    headers['Content-Type'] = 'application/json';
  }
  return check(await fetch(url, { ...opts, headers, body }));
}

const prefetched = new Map(); // 'json ' | 'text ' + path → promise, taken by the first reader

/** Starts a GET now for a reader that comes later (within a few seconds). */
export function prefetch(path, as = 'json') {
  const key = `${as} ${path}`;
  if (prefetched.has(key)) return prefetched.get(key);
  // index.html may have asked already (only with the token this module also sends).
  const early = window.orchesisEarly && window.orchesisEarly[path];
  if (early) delete window.orchesisEarly[path];
  const p = (early ? early.then(check) : request(path)).then((r) => (as === 'json' ? r.json() : r.text()));
  p.catch(() => {});
  prefetched.set(key, p);
  setTimeout(() => { if (prefetched.get(key) === p) prefetched.delete(key); }, 5000);
  return p;
}

function takePrefetched(key) {
  const p = prefetched.get(key);
  if (p) prefetched.delete(key);
  return p;
}

export async function getJson(path, opts) {
  if (!opts) { const p = takePrefetched(`json ${path}`); if (p) return p; }
  return (await request(path, opts)).json();
}
export async function postJson(path, body) { return (await request(path, { method: 'POST', body })).json(); }
export async function getText(path) {
  const p = takePrefetched(`text ${path}`);
  if (p) return p;
  return (await request(path)).text();
}
export async function getBlob(path, opts) { return (await request(path, opts)).blob(); }

/** `?a=1&b=2` from an object, skipping empty values. */
export function qs(params) {
  const p = new URLSearchParams();
  for (const [k, v] of Object.entries(params || {})) if (v !== undefined && v !== null && v !== '') p.set(k, v);
  const s = p.toString();
  return s ? `?${s}` : '';
}

/**
 * What this browser may do, from `GET /api/v1/access` (always 200): `{anonymous_read, token:
 * none|valid|invalid, scope}`; `canRead` and `canWrite` derived from it.
 */
export async function probeAccess() {
  const a = await getJson('/api/v1/access');
  a.canRead = a.token === 'valid' || a.anonymous_read;
  a.canWrite = a.token === 'valid' && (a.scope === 'upload' || a.scope === 'admin');
  return a;
}

/**
 * Follows a job's Server-Sent Events (`GET /jobs/{id}/events`) over fetch, since EventSource
 * cannot send the Authorization header. Calls onEvent(type, job) until the job ends.
 */
export async function followJob(id, onEvent, signal) {
  const res = await check(await fetch(`${API}/jobs/${id}/events`, { headers: authHeaders(), signal }));
  const reader = res.body.pipeThrough(new TextDecoderStream()).getReader();
  let buf = '';
  for (;;) {
    const { value, done } = await reader.read();
    if (done) return;
    buf += value;
    let i;
    while ((i = buf.indexOf('\n\n')) >= 0) {
      const block = buf.slice(0, i);
      buf = buf.slice(i + 2);
      let type = 'message';
      const data = [];
      for (const line of block.split('\n')) {
        if (line.startsWith('event:')) type = line.slice(6).trim();
        else if (line.startsWith('data:')) data.push(line.slice(5).replace(/^ /, ''));
      }
      if (!data.length) continue;
      let job;
      try { job = JSON.parse(data.join('\n')); } catch { continue; }
      onEvent(type, job);
      if (type === 'done') { reader.cancel().catch(() => {}); return; }
    }
  }
}
