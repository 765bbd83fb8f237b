// The Laban query composer: a palette of direction signs × levels for a chosen body-part column
// that writes the query text, the text itself (checked live by the server: a query that does not
// parse comes back as a 400 naming the byte and what was expected there), options (mirror,
// tempo range, tolerance, how many) and the hits; a hit opens the player at its start with the
// matched symbols highlighted.

import { getJson, ApiError } from './api.js';
import { h, mount, field, fmtSecs, debounce, errorText } from './dom.js';
import { link, replaceParams } from './router.js';

export const PARTS = ['right_arm', 'left_arm', 'right_upper_arm', 'right_forearm', 'left_upper_arm', 'left_forearm',
  'right_leg', 'left_leg', 'right_support', 'left_support', 'support', 'torso', 'head'];
// The palette's 3 × 3 grid as the performer faces forward (up the page).
const GRID = ['left-forward', 'forward', 'right-forward', 'left', 'place', 'right', 'left-back', 'back', 'right-back'];
const LEVELS = ['high', 'middle', 'low'];

/** A direction sign's outline in a 30 × 30 box, simplified as the staff draws it. */
function signPath(dir) {
  switch (dir) {
    case 'place': return 'M7 4H23V26H7Z';
    case 'forward': return 'M7 10L15 3L23 10V26H7Z';
    case 'back': return 'M7 4H23V20L15 27L7 20Z';
    case 'right': return 'M6 3L25 15L6 27Z';
    case 'left': return 'M24 3L5 15L24 27Z';
    case 'right-forward': return 'M7 4H15L23 12V26H7Z';
    case 'left-forward': return 'M15 4H23V26H7V12Z';
    case 'right-back': return 'M7 4H23V18L15 26H7Z';
    case 'left-back': return 'M7 4H23V26H15L7 18Z';
    default: return 'M7 4H23V26H7Z';
  }
}

export function signSvg(dir, level) {
  const ns = 'http://www.w3.org/2000/svg';
  const svg = document.createElementNS(ns, 'svg');
  svg.setAttribute('viewBox', '0 0 30 30');
  svg.setAttribute('aria-hidden', 'true');
  const id = `stripe-${Math.random().toString(36).slice(2, 8)}`;
  if (level === 'high') {
    const defs = document.createElementNS(ns, 'defs');
    defs.innerHTML = `<pattern id="${id}" width="4" height="4" patternUnits="userSpaceOnUse" patternTransform="rotate(45)"><rect width="4" height="4" fill="#fff"/><line x1="0" y1="0" x2="0" y2="4" stroke="#000" stroke-width="2"/></pattern>`;
    svg.append(defs);
  }
  const p = document.createElementNS(ns, 'path');
  p.setAttribute('d', signPath(dir));
  p.setAttribute('fill', level === 'high' ? `url(#${id})` : level === 'low' ? '#000' : '#fff');
  p.setAttribute('stroke', '#000');
  p.setAttribute('stroke-width', '1.5');
  svg.append(p);
  if (level === 'middle') {
    const c = document.createElementNS(ns, 'circle');
    c.setAttribute('cx', '15'); c.setAttribute('cy', '16'); c.setAttribute('r', '2.2'); c.setAttribute('fill', '#000');
    svg.append(c);
  }
  return svg;
}

/** Appends `item` to the track of `part` in the query text (a new track if it has none). */
export function appendItem(text, part, item) {
  const tracks = text.split(';').map((s) => s.trim()).filter(Boolean);
  const i = tracks.findIndex((t) => t.split(':')[0].trim() === part);
  if (i >= 0) tracks[i] = `${tracks[i].replace(/,\s*$/, '')}, ${item}`;
  else tracks.push(`${part}: ${item}`);
  return tracks.join(' ; ');
}

export async function renderSearch(main, params) {
  const text = h('textarea', { id: 'query-text', spellcheck: false, 'aria-describedby': 'query-help query-error' }, params.get('q') || '');
  const part = h('select', { id: 'part' }, PARTS.map((p) => h('option', { value: p, selected: p === (params.get('part') || 'right_arm') }, p)));
  const dur = h('select', { id: 'duration' }, ['0.5', '1', '1.5', '2', '2.5', '3', '4'].map((d) => h('option', { value: d, selected: d === '1' }, `${d} beat${d === '1' ? '' : 's'}`)));
  const mirror = h('input', { type: 'checkbox', id: 'opt-mirror', checked: params.get('mirror') === '1' });
  const tempoMin = h('input', { type: 'number', id: 'opt-tempo-min', min: 0.25, max: 4, step: 0.05, value: params.get('tmin') || '', placeholder: '0.7' });
  const tempoMax = h('input', { type: 'number', id: 'opt-tempo-max', min: 0.25, max: 4, step: 0.05, value: params.get('tmax') || '', placeholder: '1.4' });
  const tol = h('input', { type: 'number', id: 'opt-tol', min: 0, max: 1, step: 0.05, value: params.get('tol') || '', placeholder: 'default' });
  const top = h('input', { type: 'number', id: 'opt-top', min: 1, max: 1000, step: 1, value: params.get('top') || '', placeholder: '10' });
  const sent = h('p', { class: 'muted', id: 'query-sent' });
  const error = h('div', { id: 'query-error', role: 'alert' });
  const status = h('p', { class: 'muted', role: 'status', id: 'query-status' });
  const hits = h('ol', { class: 'hits', id: 'hits', 'aria-label': 'Hits' });

  const palette = h('div', { class: 'levels row', role: 'group', 'aria-label': 'Direction signs by level' },
    LEVELS.map((level) => h('div', { class: 'field' }, h('span', { class: 'muted' }, level),
      h('div', { class: 'palette' }, GRID.map((dir) => h('button', {
        type: 'button', class: 'sign', dataset: { dir, level }, 'aria-label': `${dir} ${level}`, title: `${dir} ${level}`,
        onclick: () => add(`${dir} ${level} ${dur.value}`),
      }, signSvg(dir, level), h('span', {}, dir.replace('-', ' '))))))));
  const extra = h('div', { class: 'row' },
    h('button', { type: 'button', class: 'secondary', onclick: () => add(`hold ${dur.value}`) }, 'Hold'),
    h('button', { type: 'button', class: 'secondary', onclick: () => add(`_ ${dur.value}`) }, 'Anything (_)'),
    h('button', { type: 'button', class: 'secondary', onclick: () => { text.value = ''; run(); } }, 'Clear'));

  function add(item) {
    text.value = appendItem(text.value, part.value, item);
    run();
  }

  function options() {
    const o = [];
    if (mirror.checked) o.push('@mirror');
    if (tempoMin.value && tempoMax.value) o.push(`@tempo=${tempoMin.value}..${tempoMax.value}`);
    if (tol.value !== '') o.push(`@tol=${tol.value}`);
    if (top.value) o.push(`@top=${top.value}`);
    return o.join(' ');
  }

  let seq = 0;
  async function search() {
    const q = [text.value.trim(), options()].filter(Boolean).join(' ');
    replaceParams({ q: text.value.trim(), part: part.value, mirror: mirror.checked ? '1' : '', tmin: tempoMin.value, tmax: tempoMax.value, tol: tol.value, top: top.value });
    sent.textContent = q ? `Query: ${q}` : '';
    if (!text.value.trim()) { mount(error); mount(hits); status.textContent = 'Compose a query with the palette or type one.'; return; }
    const mine = ++seq;
    status.textContent = 'Searching…';
    try {
      const res = await getJson(`search?q=${encodeURIComponent(q)}`);
      if (mine !== seq) return;
      mount(error);
      text.removeAttribute('aria-invalid');
      status.textContent = `${res.hits.length} hit(s) among ${res.scores} score(s) in ${res.took_ms.toFixed(1)} ms · ${res.query}`;
      mount(hits, res.hits.map(hitItem));
    } catch (e) {
      if (mine !== seq) return;
      mount(hits);
      status.textContent = '';
      if (e instanceof ApiError && e.code === 'invalid-laban-query') {
        text.setAttribute('aria-invalid', 'true');
        const pos = Number.isFinite(e.position) ? e.position : null;
        mount(error, h('p', { class: 'error' }, e.detail),
          pos !== null ? h('div', { class: 'parse-error', dataset: { position: pos } }, `${q}\n${' '.repeat(pos)}^ expected ${e.expected || '…'}`) : null);
      } else {
        mount(error, h('p', { class: 'error' }, errorText(e)));
      }
    }
  }
  const run = debounce(search, 250);
  text.addEventListener('input', run);
  for (const el of [mirror, tempoMin, tempoMax, tol, top]) el.addEventListener('input', run);

  mount(main, h('h1', {}, 'Find a passage by Laban symbols'),
    h('div', { class: 'composer' },
      h('section', { class: 'panel', 'aria-labelledby': 'palette-h' }, h('h2', { id: 'palette-h' }, 'Palette'),
        h('div', { class: 'row' }, field('Body-part column', part), field('Length', dur)), palette, extra),
      h('section', { class: 'panel', 'aria-labelledby': 'text-h' }, h('h2', { id: 'text-h' }, 'Query'),
        h('label', { for: 'query-text' }, 'Query text'),
        text,
        h('p', { class: 'muted', id: 'query-help' }, 'part: direction level beats, … ; another_part: … — e.g. right_arm: forward high 1, right middle 1'),
        error,
        h('div', { class: 'row' },
          h('span', {}, mirror, h('label', { for: 'opt-mirror' }, ' Mirror (left ↔ right)')),
          field('Tempo from', tempoMin), field('to', tempoMax), field('Tolerance 0–1', tol), field('Hits', top)),
        sent, status, hits)));
  await search();
  return { dispose() {} };
}

function hitItem(hit) {
  const hl = hit.symbols.filter((s) => s.kind === 'direction').map((s) => `${s.part}@${s.start_beat}`).join(',');
  const t = hit.t_start_ms / 1000;
  const href = link(['takes', hit.take_id], { t: t.toFixed(3), motion: hit.motion_id, hl, from: t.toFixed(3), to: (hit.t_end_ms / 1000).toFixed(3) });
  return h('li', {}, h('a', { href, dataset: { motion: hit.motion_id, tStart: hit.t_start_ms, tEnd: hit.t_end_ms } },
    h('strong', {}, hit.motion_name), ' ',
    h('span', {}, `${fmtSecs(t)}–${fmtSecs(hit.t_end_ms / 1000)} (beats ${hit.start_beat}–${hit.end_beat})`),
    h('span', { class: 'muted' }, ` · similarity ${(hit.similarity * 100).toFixed(0)} %${hit.mirrored ? ' · mirrored' : ''} · tempo ${hit.tempo.toFixed(2)}×`),
    h('div', {}, hit.symbols.map((s) => h('span', { class: 'sym-chip' },
      s.kind === 'direction' ? `${s.part} ${s.dir} ${s.level}` : `${s.part} turn ${s.rotation} ${s.eighths}/8`)))));
}
