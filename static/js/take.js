// The take page: the player (every camera view, the 3D skeleton and the Laban staff on one clock,
// with transport, keys, speed and a loop range), exports with copyable API links, uploads onto
// the take and its jobs. Deep link: `#/takes/ID?t=12.5&motion=ID&hl=part@beat,…&from=&to=`.

import { getJson, getBlob, token, prefetch } from './api.js';
import { h, mount, field, fmtSecs, fmtBytes, debounce, errorText } from './dom.js';
import { link, replaceParams } from './router.js';
import { Clock, bindKeys } from './player.js';
import { ImageSequenceView, VideoView } from './views.js';
import { StaffView } from './staff.js';
import { SkeletonView } from './skeleton3d.js';
import { UploadPanel } from './upload.js';
import { JobsPanel } from './jobs.js';

/** The motion a take page shows: the one the link names, else the first with a score. */
function chooseMotion(motions, params) {
  return motions.find((m) => m.id === params.get('motion')) || motions.find((m) => m.score_sha256) || motions[0] || null;
}

/**
 * Starts the take page's requests before its modules and the access check are done: the media
 * listing, and beside it (not after it) the motion and its score.
 */
export function prefetchTake(takeId, params) {
  prefetch(`takes/${takeId}/media`);
  prefetch(`takes/${takeId}`);
  prefetch(`cameras?take=${takeId}&limit=1000`);
  prefetch(`motions?take=${takeId}&limit=1000`).then((page) => {
    const m = chooseMotion(page.items, params);
    if (!m) return;
    prefetch(`motions/${m.id}.json`);
    if (m.score_sha256) {
      prefetch(`motions/${m.id}/score.svg`, 'text');
      prefetch(`motions/${m.id}/score.json`);
    }
  }).catch(() => {});
}

export async function renderTake(main, takeId, params, access) {
  const disposers = [];
  const playerBox = h('section', { class: 'player', 'aria-label': 'Player' }, h('p', { class: 'muted' }, 'Loading the take…'));
  const exportsBox = h('section', { class: 'panel', 'aria-labelledby': 'exports-h' });
  const assetsBox = h('section', { class: 'panel', 'aria-labelledby': 'assets-h' });
  const title = h('h1', {}, 'Take');
  const sub = h('p', { class: 'muted' });
  const side = h('div', { class: 'side' }, exportsBox);
  mount(main, title, sub, h('div', { class: 'take-grid' }, playerBox, side), assetsBox);

  let player = null;
  let generation = 0;
  const load = async (first) => {
    const mine = ++generation;
    // The records the player starts from are small and come quickly; the media listing (every
    // frame of every camera) comes last, and only the camera views wait for it.
    const mediaP = getJson(`takes/${takeId}/media`).then((m) => { performance.mark('take-media'); return m; });
    const [take, motions, cameras] = await Promise.all([getJson(`takes/${takeId}`),
      getJson(`motions?take=${takeId}&limit=1000`), getJson(`cameras?take=${takeId}&limit=1000`)]);
    if (mine !== generation) return;
    title.textContent = take.name;
    document.title = `${take.name} · Orchesis`;
    mediaP.then((media) => {
      if (mine !== generation) return;
      const counts = ` · ${media.cameras.length} camera(s) · ${media.views.length} view(s) · ${media.motions.length} motion(s)${take.fps ? ` · ${take.fps} fps` : ''}`;
      mount(sub, counts);
      getJson(`sessions/${take.session_id}`).then((session) => {
        mount(sub, h('a', { href: link(['takes'], { session: session.id }) }, session.title), counts);
      }).catch(() => {});
      renderExports(exportsBox, media);
      renderAssets(assetsBox, media);
    }).catch(() => {});
    const p = first ? params : new URLSearchParams({ ...Object.fromEntries(params), t: player ? String(player.clock.time) : params.get('t') || '' });
    if (player) { player.dispose(); player = null; }
    const built = await buildPlayer(playerBox, { take, motions: motions.items, cameras: cameras.items, mediaP }, p);
    // A newer load started meanwhile: it owns the box.
    if (mine !== generation) built.dispose(); else player = built;
  };
  const reload = debounce(() => load(false).catch((e) => mount(playerBox, h('p', { class: 'error' }, errorText(e)))), 400);

  if (access.canWrite) {
    const jobs = new JobsPanel(takeId, { canWrite: true, onFinished: (job) => { if (job.state === 'succeeded') reload(); } });
    const uploads = new UploadPanel({ id: takeId }, { onUploaded: () => jobs.poke(), onDone: () => { jobs.poke(); reload(); } });
    side.append(uploads.el, jobs.el);
    disposers.push(() => jobs.dispose());
  } else {
    const jobs = new JobsPanel(takeId, { canWrite: false });
    side.append(jobs.el);
    disposers.push(() => jobs.dispose());
  }
  await load(true);
  return { dispose: () => { if (player) player.dispose(); disposers.forEach((d) => d()); } };
}

function parseHighlights(text) {
  if (!text) return [];
  return text.split(',').map((s) => {
    const [part, beat] = s.split('@');
    return { part, start_beat: Number(beat) };
  }).filter((s) => s.part && Number.isFinite(s.start_beat));
}

async function buildPlayer(box, { take, motions, cameras, mediaP }, params) {
  const started = performance.now();
  box.dataset.interactive = 'false';
  const motion = chooseMotion(motions, params);
  const motionJson = motion ? getJson(`motions/${motion.id}.json`) : Promise.resolve(null);
  const fps = take.fps || (motion && motion.fps) || 30;
  const frames = Math.max(1, take.frame_count || 0, motion ? motion.frame_count : 0);
  const clock = new Clock({ fps, duration: frames / fps });
  const t0 = Number(params.get('t'));
  if (Number.isFinite(t0) && t0 > 0) clock.time = Math.min(clock.bounds()[1], Math.round(t0 * fps + 1e-6) / fps);
  const from = Number(params.get('from'));
  const to = Number(params.get('to'));
  if (params.get('from') && Number.isFinite(from) && Number.isFinite(to) && to > from) clock.loop = { from, to };

  const viewGrid = h('div', { class: 'views', 'aria-label': 'Camera views' }, h('p', { class: 'muted' }, 'Loading the camera views…'));
  const stage = h('div', { class: 'stage' });
  const views = [];
  const parts = { views, skeleton: null, staff: null };
  const transport = buildTransport(clock, motion);
  mount(box, viewGrid, stage, transport.el);
  const unbindKeys = bindKeys(clock);

  // The staff loads while the motion does; the 3D view takes the first place in the stage.
  const slot3d = h('div');
  stage.append(slot3d);
  if (motion && motion.score_sha256) {
    parts.staff = new StaffView(motion, clock, parseHighlights(params.get('hl')));
    stage.append(parts.staff.el);
  } else {
    stage.append(h('p', { class: 'muted staff' }, motion ? 'The score is being written (notate job).' : 'No score without a motion.'));
  }
  // three.js (2 MB) is compiled only when there is a skeleton to show, and beside the requests.
  // The 3D view and the camera views come up side by side: frames load while the motion does.
  const skeletonDone = (async () => {
    const motionData = await motionJson.then((m) => { performance.mark('take-motion'); return m; }).catch((e) => { slot3d.replaceWith(h('p', { class: 'error' }, errorText(e))); return null; });
    if (motionData) {
      parts.skeleton = new SkeletonView(motionData, cameras, clock);
      slot3d.replaceWith(parts.skeleton.el);
      parts.skeleton.fit();
      performance.mark('take-skeleton');
    } else if (!motion) {
      slot3d.replaceWith(h('p', { class: 'muted scene3d' }, 'No motion yet: upload a mocap file (or wait for its import).'));
    }
  })();
  const viewsDone = (async () => {
    const media = await mediaP;
    // Image sequences may be longer than the motion: the clock spans the longest.
    const longest = Math.max(frames, ...media.views.map((v) => v.frame_count));
    if (longest > frames) { clock.duration = longest / fps; clock.emit(); }
    views.push(...media.views.map((v) => (v.video ? new VideoView(v, clock) : new ImageSequenceView(v, clock))));
    mount(viewGrid, views.length ? views.map((v) => v.el) : h('p', { class: 'muted' }, 'No camera media yet: drop videos or image folders onto the take.'));
    await Promise.all(views.map((v) => v.firstFrame.catch(() => {})));
  })();
  await Promise.all([
    skeletonDone,
    viewsDone,
    parts.staff ? parts.staff.ready.catch((e) => parts.staff.el.append(h('p', { class: 'error' }, errorText(e)))) : null,
  ]);
  clock.emit();
  // The page is interactive: every view shows its first frame and the controls answer.
  performance.mark('take-interactive');
  box.dataset.interactive = 'true';
  box.dataset.buildMs = String(Math.round(performance.now() - started));

  const unsubUrl = clock.on(debounce(() => { if (!clock.playing) replaceParams({ t: clock.time.toFixed(3) }); }, 300));
  return {
    clock,
    dispose() {
      unsubUrl();
      unbindKeys();
      views.forEach((v) => v.dispose());
      if (parts.skeleton) parts.skeleton.dispose();
      if (parts.staff) parts.staff.dispose();
      transport.dispose();
      clock.dispose();
    },
  };
}

function buildTransport(clock, motion) {
  const play = h('button', { type: 'button', id: 'play', 'aria-keyshortcuts': 'Space', onclick: () => clock.toggle() }, 'Play');
  const back = h('button', { type: 'button', class: 'secondary', 'aria-label': 'Previous frame', 'aria-keyshortcuts': 'ArrowLeft', onclick: () => clock.step(-1) }, '◀ frame');
  const fwd = h('button', { type: 'button', class: 'secondary', 'aria-label': 'Next frame', 'aria-keyshortcuts': 'ArrowRight', onclick: () => clock.step(1) }, 'frame ▶');
  const speed = h('select', { id: 'speed', onchange: () => { clock.rate = Number(speed.value); if (clock.playing) clock.play(clock.rate); } },
    [0.25, 0.5, 1, 1.5, 2].map((r) => h('option', { value: r, selected: r === 1 }, `${r}×`)));
  const slider = h('input', { type: 'range', id: 'scrub', min: 0, max: clock.bounds()[1], step: 1 / clock.fps, value: clock.time,
    'aria-label': 'Time', oninput: () => { clock.pause(); clock.seek(Number(slider.value)); } });
  const out = h('output', { id: 'time', for: 'scrub', 'aria-live': 'off' });
  const loopOn = h('input', { type: 'checkbox', id: 'loop', onchange: () => { clock.looping = loopOn.checked && !!clock.loop; clock.emit(); } });
  const loopText = h('span', { class: 'muted', id: 'loop-range' });
  const setIn = h('button', { type: 'button', class: 'secondary', onclick: () => {
    const to = clock.loop ? clock.loop.to : clock.bounds()[1];
    clock.loop = { from: clock.time, to: Math.max(clock.time + 1 / clock.fps, to) }; clock.emit();
  } }, 'Loop from here');
  const setOut = h('button', { type: 'button', class: 'secondary', onclick: () => {
    const from = clock.loop ? clock.loop.from : 0;
    clock.loop = { from: Math.min(from, clock.time - 1 / clock.fps), to: clock.time }; clock.emit();
  } }, 'Loop to here');
  const copy = h('button', { type: 'button', class: 'secondary', onclick: async () => {
    const url = location.href;
    try { await navigator.clipboard.writeText(url); copy.textContent = 'Link copied'; } catch { prompt('Link to this moment', url); }
  } }, 'Copy link to this moment');
  const update = () => {
    play.textContent = clock.playing ? (clock.rate < 0 ? `Pause (◀ ${-clock.rate}×)` : 'Pause') : 'Play';
    play.setAttribute('aria-pressed', String(clock.playing));
    slider.max = clock.bounds()[1];
    if (document.activeElement !== slider) slider.value = clock.time;
    out.value = `${fmtSecs(clock.time)} · frame ${clock.frame} of ${clock.frameCount()}`;
    out.dataset.frame = String(clock.frame);
    out.dataset.time = String(clock.time);
    loopText.textContent = clock.loop ? `${fmtSecs(clock.loop.from)}–${fmtSecs(clock.loop.to)}` : 'no range';
  };
  const unsub = clock.on(update);
  update();
  const el = h('div', { class: 'transport', role: 'toolbar', 'aria-label': 'Transport (keys: space, ←/→, J/K/L)' },
    back, play, fwd, field('Speed', speed), slider, out,
    h('span', {}, loopOn, h('label', { for: 'loop' }, ' Loop'), ' ', loopText), setIn, setOut, copy,
    motion ? h('span', { class: 'muted' }, `motion: ${motion.name}`) : null);
  return { el, dispose: unsub };
}

function apiLinks(paths) {
  return h('ul', { class: 'links' }, paths.map(([label, path, file]) => {
    const url = `${location.origin}${path}`;
    const download = h('button', { type: 'button', class: 'secondary', onclick: async () => {
      try {
        const blob = await getBlob(path);
        const a = h('a', { href: URL.createObjectURL(blob), download: file });
        document.body.append(a); a.click(); a.remove();
        setTimeout(() => URL.revokeObjectURL(a.href), 10000);
      } catch (e) { download.textContent = errorText(e); }
    } }, label);
    const copy = h('button', { type: 'button', class: 'secondary', 'aria-label': `Copy the API link of ${label}`, onclick: async () => {
      const text = `curl -H "Authorization: Bearer ${token() ? '$TOKEN' : ''}" -o ${file} ${url}`;
      try { await navigator.clipboard.writeText(text); copy.textContent = 'Copied'; } catch { prompt('curl command', text); }
    } }, 'Copy curl');
    return h('li', {}, download, ' ', copy, ' ', h('code', {}, url));
  }));
}

function renderExports(box, media) {
  const items = [];
  for (const m of media.motions) {
    const stem = m.name.replace(/\.[^.]+$/, '') || 'motion';
    const paths = [
      ['JSON', `/api/v1/motions/${m.id}.json`, `${stem}.json`],
      ['BVH', `/api/v1/motions/${m.id}.bvh`, `${stem}.bvh`],
      ['MCAP', `/api/v1/motions/${m.id}.mcap`, `${stem}.mcap`],
    ];
    if (m.score_sha256) paths.push(['Score SVG', `/api/v1/motions/${m.id}/score.svg`, `${stem}.score.svg`], ['Score JSON', `/api/v1/motions/${m.id}/score.json`, `${stem}.score.json`]);
    items.push(h('h3', {}, m.name, h('span', { class: 'muted' }, ` · ${m.format}, ${m.joint_count} joints, ${m.frame_count} frames at ${m.fps} fps`)), apiLinks(paths));
  }
  mount(box, h('h2', { id: 'exports-h' }, 'Exports'),
    items.length ? items : h('p', { class: 'muted' }, 'Exports appear once a motion is imported.'),
    h('p', { class: 'muted' }, 'API: ', h('code', {}, `${location.origin}/api/v1/takes/${media.take.id}`), ' · ', h('a', { href: '/api/docs' }, 'API docs')));
}

function renderAssets(box, media) {
  const cams = new Map(media.cameras.map((c) => [c.id, c.name]));
  const frames = media.views.reduce((s, v) => s + v.frame_count, 0);
  mount(box, h('h2', { id: 'assets-h' }, 'Files'),
    h('p', { class: 'muted' }, `${frames} image-sequence frame(s) in ${media.views.filter((v) => v.frame_count).length} view(s), and:`),
    media.assets.length ? h('table', {}, h('thead', {}, h('tr', {}, ['Name', 'Kind', 'Camera', 'Size', 'SHA-256'].map((x) => h('th', { scope: 'col' }, x)))),
      h('tbody', {}, media.assets.map((a) => h('tr', {}, h('td', {}, a.name), h('td', {}, a.kind), h('td', {}, cams.get(a.camera_id) || ''),
        h('td', {}, fmtBytes(a.size)), h('td', {}, h('code', {}, a.sha256.slice(0, 16), '…'))))))
      : h('p', { class: 'muted' }, 'No other files.'));
}
