// End-to-end: the front end in Chromium against a real server. One server and one browser for the
// whole run; the steps build on each other (create a take, upload to it, play it, search it).

import { test, before, after } from 'node:test';
import assert from 'node:assert/strict';
import { mkdirSync, mkdtempSync, readFileSync, readdirSync, renameSync, rmSync, writeFileSync } from 'node:fs';
import { tmpdir } from 'node:os';
import { join } from 'node:path';
import { startServer, client, run, repo } from '../lib/server.mjs';
import { openBrowser } from '../lib/browser.mjs';

const shots = join(repo, 'target', 'e2e-screenshots');
const work = mkdtempSync(join(tmpdir(), 'orchesis-e2e-data-'));
const FPS = 30;
const CHUNK = 8192;
let server; let api; let browser; let page;
const state = {};

async function shot(name) {
  await page.screenshot({ path: join(shots, `${name}.png`), fullPage: true });
}

/** The frame each view of the player shows, and the frame the clock is at. */
async function frames() {
  return page.evaluate(() => {
    const num = (el) => Number(el.dataset.frame);
    return {
      clock: num(document.querySelector('#time')),
      cameras: [...document.querySelectorAll('.views .view')].map(num),
      skeleton: num(document.querySelector('.scene3d')),
      staff: num(document.querySelector('.staff')),
    };
  });
}

/** Waits until every view shows the frame the clock asks for (frames load asynchronously). */
async function settled() {
  try {
    await page.waitForFunction((sel) => {
      const els = [...document.querySelectorAll(sel)];
      return els.length >= 3 && els.every((e) => e.dataset.frame === e.dataset.wanted);
    }, '.views .view, .scene3d, .staff', { timeout: 15000 });
  } catch (e) {
    // Say which view did not settle, and on what.
    const state = await page.$$eval('.views .view, .scene3d, .staff', (els) => els.map((el) => {
      const v = el.querySelector('video');
      const media = v && { currentTime: v.currentTime, paused: v.paused, seeking: v.seeking, readyState: v.readyState };
      return { class: el.className, ...el.dataset, ...(media ? { media } : {}) };
    }));
    throw new Error(`the views did not settle in 15 s: ${JSON.stringify(state)} (${e.message})`);
  }
  return frames();
}

function assertAgree(f, label) {
  const all = [f.clock, ...f.cameras, f.skeleton, f.staff];
  assert.ok(f.cameras.length >= 3, `${label}: camera views (2 image sequences, 1 video) ${JSON.stringify(f)}`);
  assert.ok(Math.max(...all) - Math.min(...all) <= 1, `${label}: views disagree by more than one frame: ${JSON.stringify(f)}`);
}

before(async () => {
  mkdirSync(shots, { recursive: true });
  // A small synthetic take: 2 cameras × 6 s of arm circles and port de bras, its motion as BVH.
  const take = join(work, 'studio-take');
  run(['synth', '--out', take, '--cameras', '2', '--frames', String(6 * FPS), '--size', '160x120', '--fps', String(FPS), '--phrase', 'arm-circles,port-de-bras', '--noise', '1']);
  run(['motion', 'export', join(take, 'truth.json'), '--format', 'bvh', '--out', join(work, 'arm-circles.bvh')]);
  renameSync(join(take, 'truth.json'), join(work, 'truth.json'));
  // The same take filmed as H.264: camera 1 gets an MP4 view beside its images.
  const video = join(work, 'video-take');
  run(['synth', '--out', video, '--cameras', '1', '--frames', String(6 * FPS), '--size', '160x120', '--fps', String(FPS), '--phrase', 'arm-circles,port-de-bras', '--noise', '1', '--video']);
  renameSync(join(video, 'cam_01.mp4'), join(take, 'cam_01.mp4'));
  state.takeDir = take;
  state.bvh = readFileSync(join(work, 'arm-circles.bvh'));
  server = await startServer();
  api = client(server);
  browser = await openBrowser();
  page = await browser.context.newPage();
});

after(async () => {
  if (browser) await browser.close();
  if (server) await server.stop();
  rmSync(work, { recursive: true, force: true });
});

test('token entry, then create a take in the browser', async () => {
  await page.goto(`${server.url}/`);
  await page.waitForSelector('#banner:not([hidden])');
  assert.match(await page.textContent('#banner'), /needs an API token/);
  await page.fill('#token-input', server.token);
  await page.click('#token-form button[type=submit]');
  await page.waitForSelector('form[aria-label="New take"]');
  await page.evaluate((n) => localStorage.setItem('orchesis.chunkSize', String(n)), CHUNK);
  await page.fill('input[name=new_session]', 'Spring rehearsal');
  await page.fill('input[name=name]', 'arm circles');
  await page.click('form[aria-label="New take"] button[type=submit]');
  await page.waitForURL(/#\/takes\/[0-9a-f-]{36}$/);
  state.take = page.url().split('/').pop();
  await page.waitForSelector('#drop-zone');
  await shot('01-new-take');
});

test('upload the image-sequence take folder and a BVH whose tus upload is interrupted and resumed', async () => {
  // The folder: calibration first (its import makes the cameras), then the frames of each camera.
  await page.setInputFiles('#upload-folder', state.takeDir);
  await page.waitForFunction(() => {
    const rows = [...document.querySelectorAll('.uploads li[data-kind=image-sequence]')];
    return rows.length === 2 && rows.every((r) => r.dataset.state === 'done');
  }, null, { timeout: 90000 });
  await page.waitForSelector('.uploads li[data-kind=video][data-state=done]');
  const cams = await api.get(`cameras?take=${state.take}`);
  assert.equal(cams.items.length, 2);
  const videos = (await api.get(`assets?take=${state.take}`)).items.filter((a) => a.kind === 'video');
  assert.deepEqual(videos.map((v) => [v.name, v.camera_id]), [['cam_01.mp4', cams.items.find((c) => c.name === 'cam_01').id]]);

  // The BVH is dropped onto the take; the connection drops during its second PATCH (tus retries
  // and asks the server for its offset), then the page is reloaded during the fourth.
  let patches = 0;
  let held = null;
  const sawFourth = new Promise((resolve) => {
    page.route('**/api/v1/uploads/*', async (route) => {
      if (route.request().method() !== 'PATCH') return route.fallback();
      patches++;
      if (patches === 2) { state.injected = route.request().url(); return route.abort('connectionreset'); }
      if (patches === 4) { held = route; resolve(); return undefined; }
      return route.fallback();
    });
  });
  const drop = async () => {
    const dt = await page.evaluateHandle(({ b64 }) => {
      const bytes = Uint8Array.from(atob(b64), (c) => c.charCodeAt(0));
      const t = new DataTransfer();
      t.items.add(new File([bytes], 'arm-circles.bvh', { type: 'application/x-bvh', lastModified: 1765000000000 }));
      return t;
    }, { b64: state.bvh.toString('base64') });
    await page.dispatchEvent('#drop-zone', 'drop', { dataTransfer: dt });
  };
  assert.ok(state.bvh.length > 6 * CHUNK, `the BVH has ${state.bvh.length} bytes`);
  await drop();
  await sawFourth;
  const beforeReload = await page.$eval('.uploads li[data-kind=mocap]', (li) => ({ ...li.dataset }));
  assert.ok(Number(beforeReload.resumedFrom) > 0, `resumed after the dropped connection: ${JSON.stringify(beforeReload)}`);
  await shot('02-uploading');
  await page.unroute('**/api/v1/uploads/*');
  void held;
  await page.reload();
  await page.waitForSelector('[data-unfinished="1"]');
  assert.match(await page.textContent('[data-unfinished]'), /arm-circles\.bvh/);
  // Dropped again, it resumes; slowed down here so that it can be paused and resumed by hand.
  await page.route('**/api/v1/uploads/*', async (route) => {
    if (route.request().method() === 'PATCH') await new Promise((r) => setTimeout(r, 150));
    return route.fallback();
  });
  await drop();
  const li = '.uploads li[data-kind=mocap]';
  await page.waitForFunction((sel) => Number(document.querySelector(sel)?.dataset.sent) > 0, li);
  const resumedAfterReload = Number(await page.getAttribute(li, 'data-resumed-from'));
  assert.ok(resumedAfterReload >= 3 * CHUNK, `resumed after the reload at ${resumedAfterReload}`);
  await page.click(`${li} button`);
  await page.waitForSelector(`${li}[data-state=paused]`);
  await page.waitForTimeout(400);
  const pausedAt = Number(await page.getAttribute(li, 'data-sent'));
  await page.waitForTimeout(600);
  assert.equal(Number(await page.getAttribute(li, 'data-sent')), pausedAt, 'no bytes go up while paused');
  assert.ok(pausedAt < state.bvh.length);
  await page.click(`${li} button`);
  const row = await page.waitForSelector('.uploads li[data-kind=mocap][data-state=done]', { timeout: 30000 });
  await page.unroute('**/api/v1/uploads/*');
  const after = await row.evaluate((el) => ({ ...el.dataset }));
  assert.ok(Number(after.resumedFrom) >= pausedAt, `resumed after the pause at ${after.resumedFrom}`);
  const asset = await api.get(`assets/${after.asset}`);
  assert.equal(asset.size, state.bvh.length);
  assert.equal(asset.sha256, (await import('node:crypto')).createHash('sha256').update(state.bvh).digest('hex'));
});

test('the jobs the uploads started finish, followed live', async () => {
  await page.waitForSelector('.jobs li[data-kind=notate][data-state=succeeded]', { timeout: 90000 });
  await page.waitForSelector('.jobs li[data-kind=import][data-state=succeeded]');
  await page.waitForSelector('.player[data-interactive=true] .staff svg', { timeout: 30000 });
  await shot('03-jobs-done');
});

test('the player: cameras, skeleton and staff agree within a frame after play, seek and step', async () => {
  await page.waitForSelector('.player[data-interactive=true] .scene3d canvas');
  assert.equal(await page.$$eval('.views .view[data-kind=video]', (v) => v.length), 1);
  let f = await settled();
  assertAgree(f, 'at load');
  await page.click('#play');
  await page.waitForTimeout(900);
  await page.keyboard.press('Space');
  f = await settled();
  assert.ok(f.clock > 10, `played: ${JSON.stringify(f)}`);
  assertAgree(f, 'after play');
  // Seek with the time slider.
  await page.locator('#scrub').fill('1.2');
  f = await settled();
  assert.equal(f.clock, Math.floor(1.2 * FPS + 1e-6));
  assertAgree(f, 'after seek');
  // Step with the keys.
  await page.locator('body').click({ position: { x: 5, y: 5 } });
  for (let i = 0; i < 3; i++) await page.keyboard.press('ArrowRight');
  await page.keyboard.press('ArrowLeft');
  f = await settled();
  assert.equal(f.clock, Math.floor(1.2 * FPS + 1e-6) + 2);
  assertAgree(f, 'after stepping');
  // Click a symbol on the staff: the clock goes to its start.
  const syms = await page.$$('.staff rect.sym[data-kind=direction]');
  const sym = syms[Math.floor(syms.length / 2)];
  const tStart = Number(await sym.getAttribute('data-t-start'));
  await sym.scrollIntoViewIfNeeded();
  await sym.click();
  f = await settled();
  assert.equal(f.clock, Math.floor((tStart / 1000) * FPS + 1e-6));
  assertAgree(f, 'after clicking a symbol');
  // J/K/L: L plays forwards, K pauses.
  await page.keyboard.press('l');
  await page.waitForTimeout(300);
  await page.keyboard.press('k');
  f = await settled();
  assertAgree(f, 'after L/K');
  await shot('04-player');
});

test('compose the planted passage with the palette, find it, open it at its time', async () => {
  const motions = await api.get(`motions?take=${state.take}`);
  const motion = motions.items[0];
  const score = await api.get(`motions/${motion.id}/score.json`);
  // Plant: three consecutive direction signs of one arm column of this motion's own score.
  const durations = [0.5, 1, 1.5, 2, 2.5, 3, 4];
  let planted = null;
  for (const part of ['right_arm', 'left_arm', 'right_upper_arm', 'left_upper_arm']) {
    const col = score.symbols.filter((s) => s.part === part && s.kind === 'direction' && durations.includes(s.dur_beats));
    for (let i = 1; i + 3 <= col.length && !planted; i++) {
      const three = col.slice(i, i + 3);
      const contiguous = three.every((s, k) => k === 0 || Math.abs(three[k - 1].start_beat + three[k - 1].dur_beats - s.start_beat) < 1e-9);
      if (contiguous) planted = { part, symbols: three };
    }
    if (planted) break;
  }
  assert.ok(planted, 'the score has three contiguous direction signs in an arm column');

  await page.click('a[data-nav=search]');
  await page.waitForSelector('#query-text');
  // A query that does not parse is answered with where and what.
  await page.fill('#query-text', 'right_arm: forwards');
  await page.waitForSelector('.parse-error');
  assert.match(await page.textContent('#query-error'), /expected/);
  await page.fill('#query-text', '');
  await page.selectOption('#part', planted.part);
  for (const s of planted.symbols) {
    await page.selectOption('#duration', String(s.dur_beats));
    await page.click(`.palette button[data-dir="${s.dir}"][data-level="${s.level}"]`);
  }
  const text = await page.inputValue('#query-text');
  assert.equal(text, `${planted.part}: ${planted.symbols.map((s) => `${s.dir} ${s.level} ${s.dur_beats}`).join(', ')}`);
  await page.waitForSelector(`#hits a[data-motion="${motion.id}"]`, { timeout: 15000 });
  // Arm circles repeat: the planted window is one of the hits, the one nearest its start.
  const starts = await page.$$eval(`#hits a[data-motion="${motion.id}"]`, (as) => as.map((a) => Number(a.dataset.tStart)));
  const plantedMs = planted.symbols[0].t_start_ms;
  const hitStart = starts.reduce((best, t) => (Math.abs(t - plantedMs) < Math.abs(best - plantedMs) ? t : best), starts[0]);
  assert.ok(Math.abs(hitStart - plantedMs) <= 60000 / score.tempo.bpm, `hits at ${starts} ms, planted at ${plantedMs} ms`);
  const hit = await page.$(`#hits a[data-motion="${motion.id}"][data-t-start="${hitStart}"]`);
  await shot('05-search');
  await hit.click();
  await page.waitForSelector('.player[data-interactive=true] .staff rect.sym.hl');
  const f = await settled();
  // The link carries t in milliseconds' precision; the player lands on the nearest frame.
  assert.equal(f.clock, Math.round(Number((hitStart / 1000).toFixed(3)) * FPS));
  assertAgree(f, 'opened from the hit');
  assert.ok((await page.$$('.staff rect.sym.hl')).length >= 1);
  await shot('06-hit-in-player');
});

test('the archive browser: cards, filters, free text, paging and deep links', async () => {
  await page.goto(`${server.url}/#/takes`);
  const card = await page.waitForSelector(`.card[data-take="${state.take}"] img`);
  assert.ok(await card.evaluate((img) => img.complete && img.naturalWidth > 0));
  assert.match(await page.textContent(`.card[data-take="${state.take}"]`), /2 cameras/);
  assert.match(await page.textContent(`.card[data-take="${state.take}"]`), /3 views/);
  await page.fill('input[name=q]', 'circles');
  await page.click('form[role=search] button[type=submit]');
  await page.waitForURL(/q=circles/);
  await page.waitForSelector(`.card[data-take="${state.take}"] img`);
  await shot('07-browser');
  await page.goto(`${server.url}/#/takes?q=nothing-like-this`);
  await page.waitForSelector('text=No takes match.');
  for (const section of ['sessions', 'performers', 'works', 'traditions']) {
    await page.click(`a[data-nav=${section}]`);
    await page.waitForSelector(`a[data-nav=${section}][aria-current=page]`);
    await page.waitForSelector('main h1');
  }
  await page.click('a[data-nav=sessions]');
  await page.waitForSelector('text=Spring rehearsal');
  await shot('08-sessions');
});

test('a 4-camera, 60 s take: the page is interactive in under a second', async () => {
  // 4 cameras × 1,800 frames, put through the API (no browser upload of 7,200 files).
  const dir = join(work, 'long-take');
  run(['synth', '--out', dir, '--cameras', '4', '--frames', String(60 * FPS), '--size', '96x72', '--fps', String(FPS), '--phrase', 'port-de-bras,turn,arm-circles', '--noise', '0']);
  const session = await api.post('sessions', { title: 'Long take' });
  const take = await api.post('takes', { session_id: session.id, name: 'one minute, four cameras', fps: FPS });
  await api.put(take.id, 'calibration.toml', readFileSync(join(dir, 'calibration.toml')), { kind: 'calibration', type: 'application/toml' });
  let cams;
  for (let i = 0; i < 200; i++) {
    cams = (await api.get(`cameras?take=${take.id}`)).items;
    if (cams.length === 4) break;
    await new Promise((r) => setTimeout(r, 100));
  }
  assert.equal(cams.length, 4);
  const jobs = [];
  for (const cam of cams) {
    const files = readdirSync(join(dir, cam.name)).sort();
    assert.equal(files.length, 60 * FPS);
    for (const file of files) jobs.push([cam, file]);
  }
  let next = 0;
  await Promise.all(Array.from({ length: 8 }, async () => {
    while (next < jobs.length) {
      const [cam, file] = jobs[next++];
      await api.put(take.id, `${cam.name}.${file}`, readFileSync(join(dir, cam.name, file)), { kind: 'image-sequence', camera: cam.id, type: 'image/png' });
    }
  }));
  await api.put(take.id, 'truth.json', readFileSync(join(dir, 'truth.json')), { kind: 'mocap', type: 'application/json' });
  await api.waitJobs(take.id);

  // The notate job of a 60 s motion has just finished: let the server's last writes settle (the
  // SQLite checkpoint after 7,200 inserts, the search index's refresh) before timing the page.
  await new Promise((r) => setTimeout(r, 3000));
  // Three fresh pages in a row; the figure is their median (the machine is shared, and one
  // load can land on a busy moment). Each is measured from its own navigation start.
  const times = [];
  let fresh;
  for (let i = 0; i < 3; i++) {
    if (fresh) await fresh.close();
    fresh = await browser.context.newPage();
    await fresh.goto(`${server.url}/#/takes/${take.id}?t=30`);
    await fresh.waitForSelector('.player[data-interactive=true]', { timeout: 20000 });
    times.push(await fresh.evaluate(() => performance.getEntriesByName('take-interactive')[0].startTime));
    console.log(await fresh.evaluate(() => performance.getEntriesByType('mark').map((m) => `${m.name} ${m.startTime.toFixed(0)}`).join(', ')));
  }
  const ms = [...times].sort((a, b) => a - b)[1];
  console.log(`take page interactive after ${times.map((t) => t.toFixed(0)).join(', ')} ms; median ${ms.toFixed(0)} ms (4 cameras, ${60 * FPS} frames each)`);
  writeFileSync(join(shots, 'interactive-ms.txt'), `${times.map((t) => t.toFixed(1)).join(' ')}\nmedian ${ms.toFixed(1)}\n`);
  const cameras = await fresh.$$eval('.views .view', (v) => v.map((e) => Number(e.dataset.frame)));
  assert.deepEqual(cameras, [900, 900, 900, 900]);
  await fresh.screenshot({ path: join(shots, '09-long-take.png'), fullPage: true });
  // Tablet width.
  await fresh.setViewportSize({ width: 800, height: 1100 });
  await fresh.waitForTimeout(300);
  await fresh.screenshot({ path: join(shots, '10-tablet.png'), fullPage: true });
  await fresh.goto(`${server.url}/#/takes`);
  await fresh.waitForSelector(`.card[data-take="${take.id}"] img`);
  await fresh.screenshot({ path: join(shots, '11-takes-tablet.png'), fullPage: true });
  await fresh.close();
  // The issue's budget is one second; a machine shared with compilers may need more
  // (ORCHESIS_E2E_INTERACTIVE_MS), which the run then says.
  const budget = Number(process.env.ORCHESIS_E2E_INTERACTIVE_MS) || 1000;
  assert.ok(ms < budget, `interactive after ${times.join(', ')} ms (median ${ms}, budget ${budget})`);
});

test('read-only mode when anonymous read is on', async () => {
  const open = await startServer(['--anonymous-read']);
  try {
    const openApi = client(open);
    const session = await openApi.post('sessions', { title: 'Public' });
    const take = await openApi.post('takes', { session_id: session.id, name: 'public take', fps: FPS });
    const anon = await browser.context.newPage();
    // A fresh origin (another port): no token stored for it.
    await anon.goto(`${open.url}/#/takes`);
    await anon.waitForSelector(`.card[data-take="${take.id}"]`);
    assert.match(await anon.textContent('#banner'), /Read-only: browsing anonymously/);
    assert.equal(await anon.$('form[aria-label="New take"]'), null);
    await anon.goto(`${open.url}/#/takes/${take.id}`);
    await anon.waitForSelector('.player[data-interactive=true]');
    assert.equal(await anon.$('#drop-zone'), null);
    await anon.screenshot({ path: join(shots, '12-read-only.png'), fullPage: true });
    await anon.close();
  } finally {
    await open.stop();
  }
});

test('no request left the machine and no console errors', () => {
  assert.deepEqual(browser.offsite, []);
  // The composer's live check asks the server to parse what is typed: a query that does not
  // parse is a 400 by design, which Chromium reports as a failed resource load.
  // The connection reset injected into one PATCH is reported the same way.
  const errors = browser.consoleErrors.filter((e) => !(e.url.includes('/api/v1/search?') && e.text.includes('status of 400'))
    && !(e.url === state.injected && e.text.includes('ERR_CONNECTION_RESET')));
  assert.deepEqual(errors, []);
});
