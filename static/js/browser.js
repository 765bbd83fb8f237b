// The archive browser: takes (cards with filters, free text and paging), sessions, performers,
// works and traditions; forms to add sessions and takes when the token may write.

import { getJson, postJson, getBlob, qs } from './api.js';
import { h, mount, field, fmtSecs, errorText } from './dom.js';
import { link } from './router.js';

const PAGE = 24;

/** Renders the list page of `section`; returns { dispose }. */
export async function renderList(main, section, params, access) {
  const urls = [];
  const dispose = () => urls.forEach((u) => URL.revokeObjectURL(u));
  switch (section) {
    case 'sessions': await sessionsPage(main, params, access); break;
    case 'performers': await simplePage(main, 'performers', 'Performers', params,
      (p) => [h('a', { href: link(['takes'], { performer: p.id }) }, p.name), p.birth_year || '', p.notes || ''],
      ['Name', 'Born', 'Notes'], access, performerForm); break;
    case 'works': await simplePage(main, 'works', 'Works', params,
      (w) => [h('a', { href: link(['takes'], { work: w.id }) }, w.title), w.choreographer || '', w.tradition || '', w.genre || ''],
      ['Title', 'Choreographer', 'Tradition', 'Genre'], access, workForm); break;
    case 'traditions': await traditionsPage(main); break;
    default: await takesPage(main, params, access, urls);
  }
  return { dispose };
}

async function all(collection) {
  const out = [];
  let cursor;
  do {
    const page = await getJson(`${collection}${qs({ limit: 1000, cursor })}`);
    out.push(...page.items);
    cursor = page.next_cursor;
  } while (cursor && out.length < 10000);
  return out;
}

function pager(section, params, nextCursor) {
  const prev = (params.get('prev') || '').split('.').filter((x) => x !== '');
  const base = Object.fromEntries(params.entries());
  const back = prev.length ? { ...base, cursor: prev[prev.length - 1] === '0' ? '' : prev[prev.length - 1], prev: prev.slice(0, -1).join('.') } : null;
  const next = nextCursor ? { ...base, cursor: nextCursor, prev: [...prev, params.get('cursor') || '0'].join('.') } : null;
  return h('nav', { class: 'pager', 'aria-label': 'Pages' },
    back ? h('a', { class: 'button secondary', href: link([section], back) }, '← Previous') : null,
    h('span', { class: 'muted' }, `page ${prev.length + 1}`),
    next ? h('a', { class: 'button secondary', href: link([section], next), rel: 'next' }, 'Next →') : null);
}

async function takesPage(main, params, access, urls) {
  const [sessions, performers, works] = await Promise.all([all('sessions'), all('performers'), all('works')]);
  const sessionById = new Map(sessions.map((s) => [s.id, s]));
  const filters = ['q', 'session', 'performer', 'work', 'tradition', 'date_from', 'date_to'];
  const f = Object.fromEntries(filters.map((k) => [k, params.get(k) || '']));
  const select = (name, items, label) => h('select', { name },
    h('option', { value: '' }, 'any'),
    items.map((it) => h('option', { value: it.id, selected: it.id === f[name] }, label(it))));
  const form = h('form', { class: 'panel row', role: 'search', 'aria-label': 'Filter takes',
    onsubmit: (ev) => {
      ev.preventDefault();
      const data = Object.fromEntries(new FormData(form).entries());
      location.hash = link(['takes'], data);
    } },
    field('Free text', h('input', { name: 'q', type: 'search', value: f.q, placeholder: 'name or notes' })),
    field('Session', select('session', sessions, (s) => `${s.title}${s.date ? ` (${s.date})` : ''}`)),
    field('Performer', select('performer', performers, (p) => p.name)),
    field('Work', select('work', works, (w) => w.title)),
    field('Tradition', h('input', { name: 'tradition', value: f.tradition })),
    field('From', h('input', { name: 'date_from', type: 'date', value: f.date_from })),
    field('To', h('input', { name: 'date_to', type: 'date', value: f.date_to })),
    h('button', { type: 'submit' }, 'Filter'),
    h('a', { href: '#/takes', class: 'button secondary' }, 'Clear'));
  const page = await getJson(`takes${qs({ ...f, limit: PAGE, cursor: params.get('cursor') })}`);
  const list = h('ul', { class: 'cards', 'aria-label': 'Takes' });
  mount(main, h('h1', {}, 'Takes'), form,
    access.canWrite ? newTakeForm(sessions) : null,
    page.items.length ? list : h('p', { class: 'muted' }, 'No takes match.'),
    pager('takes', params, page.next_cursor));
  for (const take of page.items) list.append(takeCard(take, sessionById.get(take.session_id), urls));
}

function takeCard(take, session, urls) {
  const href = link(['takes', take.id]);
  const cover = h('a', { class: 'cover', href, 'aria-label': `Open ${take.name}` }, h('span', {}, 'no images'));
  const badges = h('div', { class: 'badges' });
  const meta = h('p', { class: 'muted' }, session ? session.title : '');
  const card = h('li', { class: 'card', dataset: { take: take.id } }, cover,
    h('div', { class: 'body' }, h('h3', {}, h('a', { href }, take.name)), meta, badges));
  getJson(`takes/${take.id}/media?frames=false`).then(async (m) => {
    const motion = m.motions[0];
    const views = m.views.length;
    const frames = Math.max(0, ...m.views.map((v) => v.frame_count));
    const fps = take.fps || (motion && motion.fps) || 30;
    const secs = motion ? motion.duration_ms / 1000 : (take.frame_count || frames) / fps;
    meta.textContent = `${session ? `${session.title} · ` : ''}${fmtSecs(secs)} · ${m.cameras.length} camera${m.cameras.length === 1 ? '' : 's'}`;
    const badge = (on, text) => h('span', { class: on ? 'badge' : 'badge no' }, text);
    mount(badges, badge(views > 0, `${views} view${views === 1 ? '' : 's'}`), badge(!!motion, 'motion'),
      badge(m.motions.some((x) => x.score_sha256), 'score'));
    if (m.thumbnail) {
      const blob = await getBlob(`assets/${m.thumbnail}/content`);
      const url = URL.createObjectURL(blob);
      urls.push(url);
      mount(cover, h('img', { src: url, alt: `First frame of ${take.name}` }));
    }
  }).catch((e) => { meta.textContent = errorText(e); });
  return card;
}

function newTakeForm(sessions) {
  const out = h('p', { role: 'status' });
  const form = h('form', { class: 'panel row', 'aria-label': 'New take',
    onsubmit: async (ev) => {
      ev.preventDefault();
      const d = Object.fromEntries(new FormData(form).entries());
      try {
        let sessionId = d.session_id;
        if (!sessionId) {
          const s = await postJson('sessions', { title: d.new_session || 'Untitled session' });
          sessionId = s.id;
        }
        const body = { session_id: sessionId, name: d.name };
        if (d.fps) body.fps = Number(d.fps);
        const take = await postJson('takes', body);
        location.hash = link(['takes', take.id]);
      } catch (e) { out.textContent = errorText(e); out.className = 'error'; }
    } },
    h('strong', {}, 'New take'),
    field('Session', h('select', { name: 'session_id' }, h('option', { value: '' }, 'a new session…'),
      sessions.map((s) => h('option', { value: s.id }, s.title)))),
    field('New session title', h('input', { name: 'new_session', placeholder: 'Spring rehearsal' })),
    field('Take name', h('input', { name: 'name', required: true })),
    field('Frames per second', h('input', { name: 'fps', type: 'number', min: '1', step: 'any', value: '30' })),
    h('button', { type: 'submit' }, 'Create take'), out);
  return form;
}

async function sessionsPage(main, params, access) {
  const q = params.get('q') || '';
  const page = await getJson(`sessions${qs({ q, limit: 100, cursor: params.get('cursor') })}`);
  const works = new Map((await all('works')).map((w) => [w.id, w]));
  const form = h('form', { class: 'panel row', role: 'search', onsubmit: (ev) => {
    ev.preventDefault(); location.hash = link(['sessions'], { q: form.q.value });
  } }, field('Free text', h('input', { name: 'q', type: 'search', value: q })), h('button', { type: 'submit' }, 'Search'));
  mount(main, h('h1', {}, 'Sessions'), form,
    access.canWrite ? sessionForm([...works.values()]) : null,
    table(['Title', 'Date', 'Place', 'Work', 'Notes'], page.items.map((s) => [
      h('a', { href: link(['takes'], { session: s.id }) }, s.title), s.date || '', s.place || '',
      s.work_id && works.get(s.work_id) ? works.get(s.work_id).title : '', s.notes || ''])),
    pager('sessions', params, page.next_cursor));
}

function table(head, rows) {
  if (!rows.length) return h('p', { class: 'muted' }, 'Nothing here yet.');
  return h('table', {}, h('thead', {}, h('tr', {}, head.map((x) => h('th', { scope: 'col' }, x)))),
    h('tbody', {}, rows.map((r) => h('tr', {}, r.map((c) => h('td', {}, c))))));
}

function createForm(title, collection, fields) {
  const out = h('span', { role: 'status' });
  const form = h('form', { class: 'panel row', 'aria-label': title, onsubmit: async (ev) => {
    ev.preventDefault();
    const body = {};
    for (const [k, v] of new FormData(form).entries()) if (v !== '') body[k] = k === 'birth_year' ? Number(v) : v;
    try { await postJson(collection, body); window.dispatchEvent(new HashChangeEvent('hashchange')); }
    catch (e) { out.textContent = errorText(e); out.className = 'error'; }
  } }, h('strong', {}, title), fields, h('button', { type: 'submit' }, 'Add'), out);
  return form;
}

function sessionForm(works) {
  return createForm('New session', 'sessions', [
    field('Title', h('input', { name: 'title', required: true })),
    field('Date', h('input', { name: 'date', type: 'date' })),
    field('Place', h('input', { name: 'place' })),
    field('Work', h('select', { name: 'work_id' }, h('option', { value: '' }, 'none'), works.map((w) => h('option', { value: w.id }, w.title)))),
  ]);
}
const performerForm = () => createForm('New performer', 'performers', [
  field('Name', h('input', { name: 'name', required: true })),
  field('Born', h('input', { name: 'birth_year', type: 'number' }))]);
const workForm = () => createForm('New work', 'works', [
  field('Title', h('input', { name: 'title', required: true })),
  field('Choreographer', h('input', { name: 'choreographer' })),
  field('Tradition', h('input', { name: 'tradition' })),
  field('Genre', h('input', { name: 'genre' }))]);

async function simplePage(main, collection, title, params, row, head, access, form) {
  const q = params.get('q') || '';
  const page = await getJson(`${collection}${qs({ q, limit: 100, cursor: params.get('cursor') })}`);
  const search = h('form', { class: 'panel row', role: 'search', onsubmit: (ev) => {
    ev.preventDefault(); location.hash = link([collection], { q: search.q.value });
  } }, field('Free text', h('input', { name: 'q', type: 'search', value: q })), h('button', { type: 'submit' }, 'Search'));
  mount(main, h('h1', {}, title), search, access.canWrite ? form() : null,
    table(head, page.items.map(row)), pager(collection, params, page.next_cursor));
}

async function traditionsPage(main) {
  const works = await all('works');
  const byTradition = new Map();
  for (const w of works) {
    if (!w.tradition) continue;
    if (!byTradition.has(w.tradition)) byTradition.set(w.tradition, []);
    byTradition.get(w.tradition).push(w);
  }
  const names = [...byTradition.keys()].sort((a, b) => a.localeCompare(b));
  mount(main, h('h1', {}, 'Traditions'),
    h('p', { class: 'muted' }, 'The traditions named by the archive\'s works. Open one to see its takes.'),
    table(['Tradition', 'Works'], names.map((t) => [
      h('a', { href: link(['takes'], { tradition: t }) }, t),
      byTradition.get(t).map((w) => w.title).join(', ')])));
}
