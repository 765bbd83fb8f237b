// Hash routes: `#/takes/ID?t=12.5` → { parts: ['takes', 'ID'], params: URLSearchParams }.

export function current() {
  const raw = location.hash.replace(/^#\/?/, '');
  const [path, query = ''] = raw.split('?');
  return { parts: path.split('/').filter(Boolean).map(decodeURIComponent), params: new URLSearchParams(query) };
}

/** The hash of a route, e.g. link(['takes', id], {t: 1.5}) → '#/takes/ID?t=1.5'. */
export function link(parts, params = {}) {
  const p = new URLSearchParams();
  for (const [k, v] of Object.entries(params)) if (v !== undefined && v !== null && v !== '') p.set(k, v);
  const q = p.toString();
  return `#/${parts.map(encodeURIComponent).join('/')}${q ? `?${q}` : ''}`;
}

/** Changes the query of the current route without adding a history entry or re-rendering. */
export function replaceParams(params) {
  const { parts, params: old } = current();
  for (const [k, v] of Object.entries(params)) {
    if (v === undefined || v === null || v === '') old.delete(k); else old.set(k, v);
  }
  const q = old.toString();
  history.replaceState(null, '', `#/${parts.map(encodeURIComponent).join('/')}${q ? `?${q}` : ''}`);
}
