// Uploads onto a take: drag and drop (files or whole folders) or file pickers; each file goes up
// by tus with its SHA-256 declared, one progress bar per file (an image sequence gets one bar per
// camera folder, counting its frames), pause and resume, and resume after a reload or a dropped
// connection (tus-js-client keeps each upload's URL in localStorage under a fingerprint of take,
// name, size and date, and asks the server for the offset it has stored).

import { Upload, defaultOptions } from './tus.js';
import { authHeaders, getJson } from './api.js';
import { h, fmtBytes, errorText } from './dom.js';

const IMAGE = /\.(png|jpe?g|webp)$/i;
const VIDEO = /\.(mp4|m4v|mov|webm|mkv)$/i;
const MOCAP = /\.(bvh|c3d|trc|csv)$/i;
const CALIBRATION = /\.(toml|qca|ya?ml|xml)$/i;
const MIME = { png: 'image/png', jpg: 'image/jpeg', jpeg: 'image/jpeg', webp: 'image/webp', mp4: 'video/mp4', m4v: 'video/mp4',
  mov: 'video/quicktime', webm: 'video/webm', mkv: 'video/x-matroska', bvh: 'application/x-bvh', c3d: 'application/x-c3d',
  trc: 'text/x-trc', csv: 'text/csv', json: 'application/json', toml: 'application/toml', yaml: 'application/yaml',
  yml: 'application/yaml', xml: 'application/xml', qca: 'application/xml' };
const FRAME_CONCURRENCY = 4;
const SHA_LIMIT = 512 * 1024 * 1024; // files above this go up without a declared digest

function chunkSize() { return Number(localStorage.getItem('orchesis.chunkSize')) || 8 * 1024 * 1024; }

async function sha256(file) {
  if (!crypto.subtle || file.size > SHA_LIMIT) return null;
  const d = await crypto.subtle.digest('SHA-256', await file.arrayBuffer());
  return [...new Uint8Array(d)].map((b) => b.toString(16).padStart(2, '0')).join('');
}

/** What a dropped file becomes: kind, asset name, and the camera folder it belongs to. */
export async function classify(path, file) {
  const parts = path.split('/').filter(Boolean);
  const base = parts[parts.length - 1];
  const dir = parts.length > 1 ? parts[parts.length - 2] : null;
  const ext = (base.split('.').pop() || '').toLowerCase();
  const type = file.type || MIME[ext] || 'application/octet-stream';
  if (IMAGE.test(base) && dir && parts.length > 1 && !/keypoints/i.test(dir)) {
    return { kind: 'image-sequence', name: `${dir}.${base}`, camera: dir, type };
  }
  if (VIDEO.test(base)) return { kind: 'video', name: base, camera: base.replace(/\.[^.]+$/, ''), type };
  if (MOCAP.test(base)) return { kind: 'mocap', name: base, type };
  if (CALIBRATION.test(base)) return { kind: 'calibration', name: base, type };
  if (ext === 'json') {
    if (dir && /keypoints/i.test(dir)) return { kind: 'keypoints', name: `${dir}.${base}`, camera: dir.replace(/_keypoints$/i, ''), type };
    if (/calib/i.test(base)) return { kind: 'calibration', name: base, type };
    const head = await file.slice(0, 200).text();
    if (head.includes('"orchesis.motion"')) return { kind: 'mocap', name: base, type };
  }
  return { kind: 'other', name: base, type };
}

/** The files of a drop, folders walked, with their paths relative to what was dropped. */
async function droppedFiles(dataTransfer) {
  const entries = [...dataTransfer.items || []].map((i) => i.webkitGetAsEntry && i.webkitGetAsEntry()).filter(Boolean);
  if (!entries.length) return [...dataTransfer.files].map((f) => ({ file: f, path: f.name }));
  const out = [];
  const walk = async (entry, prefix) => {
    if (entry.isFile) {
      const file = await new Promise((res, rej) => entry.file(res, rej));
      out.push({ file, path: prefix + entry.name });
    } else if (entry.isDirectory) {
      const reader = entry.createReader();
      for (;;) {
        const batch = await new Promise((res, rej) => reader.readEntries(res, rej));
        if (!batch.length) break;
        for (const e of batch) await walk(e, `${prefix}${entry.name}/`);
      }
    }
  };
  for (const e of entries) await walk(e, '');
  return out;
}

export class UploadPanel {
  constructor(take, { onUploaded, onDone } = {}) {
    this.take = take;
    this.onUploaded = onUploaded || (() => {});
    this.onDone = onDone || (() => {});
    this.rows = h('ul', { class: 'uploads', 'aria-label': 'Uploads' });
    this.pending = h('p', { class: 'muted' });
    const fileInput = h('input', { type: 'file', multiple: true, id: 'upload-files', onchange: (e) => this.addFiles([...e.target.files].map((f) => ({ file: f, path: f.webkitRelativePath || f.name }))) });
    const dirInput = h('input', { type: 'file', multiple: true, webkitdirectory: true, id: 'upload-folder', onchange: (e) => this.addFiles([...e.target.files].map((f) => ({ file: f, path: f.webkitRelativePath || f.name }))) });
    this.drop = h('div', { class: 'drop', id: 'drop-zone', tabindex: '-1',
      ondragover: (e) => { e.preventDefault(); this.drop.classList.add('over'); },
      ondragleave: () => this.drop.classList.remove('over'),
      ondrop: async (e) => { e.preventDefault(); this.drop.classList.remove('over'); this.addFiles(await droppedFiles(e.dataTransfer)); } },
    h('p', {}, h('strong', {}, 'Drop files or a take folder here'), ' — videos, image sequences (one folder per camera), mocap (BVH, C3D, TRC, Kinect CSV, motion JSON), calibration, keypoints.'),
    h('div', { class: 'row' }, h('label', { for: 'upload-files' }, 'Files'), fileInput, h('label', { for: 'upload-folder' }, 'Folder'), dirInput));
    this.el = h('section', { class: 'panel', 'aria-labelledby': 'upload-h' }, h('h2', { id: 'upload-h' }, 'Upload'), this.drop, this.pending, this.rows);
    this.showUnfinished();
  }

  async showUnfinished() {
    try {
      const all = await defaultOptions.urlStorage.findAllUploads();
      const mine = all.filter((u) => u.metadata && u.metadata.take === this.take.id);
      this.pending.textContent = mine.length
        ? `${mine.length} unfinished upload(s) of this take: ${mine.map((u) => u.metadata.name).join(', ')}. Drop the same files again to resume them where they stopped.`
        : '';
      this.pending.dataset.unfinished = String(mine.length);
    } catch { /* no storage: nothing to resume */ }
  }

  async addFiles(list) {
    if (!list.length) return;
    // A single dropped folder: paths are relative to it.
    const tops = new Set(list.map((x) => x.path.split('/')[0]));
    if (tops.size === 1 && list.every((x) => x.path.includes('/'))) {
      for (const x of list) x.path = x.path.split('/').slice(1).join('/');
    }
    const items = [];
    for (const x of list) items.push({ ...x, ...(await classify(x.path, x.file)) });
    // A calibration first: its import makes the cameras the other files are tied to.
    const calibrations = items.filter((i) => i.kind === 'calibration');
    const rest = items.filter((i) => i.kind !== 'calibration');
    await Promise.all(calibrations.map((c) => this.uploadOne(c)));
    const cameraNames = new Set(rest.map((i) => i.camera).filter(Boolean));
    let cameras = new Map();
    if (cameraNames.size) cameras = await this.cameras(cameraNames, calibrations.length > 0);
    for (const i of rest) if (i.camera && cameras.has(i.camera)) i.cameraId = cameras.get(i.camera);
    const sequences = new Map();
    const singles = [];
    for (const i of rest) {
      if (i.kind === 'image-sequence') {
        if (!sequences.has(i.camera)) sequences.set(i.camera, []);
        sequences.get(i.camera).push(i);
      } else singles.push(i);
    }
    await Promise.all([...singles.map((i) => this.uploadOne(i)),
      ...[...sequences.entries()].map(([cam, frames]) => this.uploadSequence(cam, frames))]);
    this.showUnfinished();
    this.onDone();
  }

  /** The take's cameras by name, waiting (up to a minute) for a calibration's import to make them. */
  async cameras(names, waitForImport) {
    const deadline = Date.now() + (waitForImport ? 60000 : 0);
    for (;;) {
      const page = await getJson(`cameras?take=${this.take.id}&limit=1000`);
      const map = new Map(page.items.map((c) => [c.name, c.id]));
      if ([...names].every((n) => map.has(n)) || Date.now() >= deadline) return map;
      await new Promise((r) => setTimeout(r, 500));
    }
  }

  row(label, total) {
    const bar = h('progress', { max: total || 1, value: 0, 'aria-label': `Upload of ${label}` });
    const text = h('span', { class: 'muted' }, 'waiting');
    const button = h('button', { class: 'secondary', type: 'button', disabled: true }, 'Pause');
    const li = h('li', { dataset: { upload: label, state: 'waiting' } }, h('span', {}, h('strong', {}, label), ' ', text), bar, button);
    this.rows.append(li);
    return { li, bar, text, button };
  }

  /** One tus upload; resolves when it is done (or failed for good). */
  startTus(item, { onProgress, onAfterHead } = {}) {
    const take = this.take.id;
    return new Promise(async (resolve, reject) => {
      const sha = await sha256(item.file).catch(() => null);
      const metadata = { take, name: item.name, filename: item.name, kind: item.kind, filetype: item.type };
      if (item.cameraId) metadata.camera = item.cameraId;
      if (sha) metadata.sha256 = sha;
      const upload = new Upload(item.file, {
        endpoint: '/api/v1/uploads',
        headers: authHeaders(),
        metadata,
        chunkSize: chunkSize(),
        retryDelays: [0, 500, 1500, 3000, 6000, 10000],
        storeFingerprintForResuming: true,
        removeFingerprintOnSuccess: true,
        uploadDataDuringCreation: item.file.size <= 1024 * 1024,
        fingerprint: async (file) => ['orchesis', take, item.kind, item.name, file.size, file.lastModified].join('/'),
        onProgress: (sent, total) => onProgress && onProgress(sent, total),
        onAfterResponse: (req, res) => {
          if (req.getMethod() === 'HEAD' && onAfterHead) onAfterHead(Number(res.getHeader('Upload-Offset')));
        },
        onSuccess: (payload) => {
          const res = payload && payload.lastResponse;
          resolve({ asset: res ? res.getHeader('Orchesis-Asset-Id') : null });
        },
        onError: (e) => reject(e),
      });
      item.upload = upload;
      try {
        const previous = await upload.findPreviousUploads();
        if (previous.length) upload.resumeFromPreviousUpload(previous[0]);
      } catch { /* start afresh */ }
      if (item.paused) return;
      upload.start();
    });
  }

  async uploadOne(item) {
    const r = this.row(item.name, item.file.size);
    r.li.dataset.kind = item.kind;
    let paused = false;
    r.button.disabled = false;
    r.button.onclick = () => {
      paused = !paused;
      if (paused) { item.upload && item.upload.abort(); r.button.textContent = 'Resume'; r.li.dataset.state = 'paused'; r.text.textContent = 'paused'; }
      else { item.upload && item.upload.start(); r.button.textContent = 'Pause'; r.li.dataset.state = 'uploading'; }
    };
    try {
      r.li.dataset.state = 'uploading';
      r.text.textContent = item.kind;
      const done = await this.startTus(item, {
        onProgress: (sent, total) => {
          r.bar.max = total; r.bar.value = sent;
          r.li.dataset.sent = String(sent);
          if (!paused) r.text.textContent = `${item.kind} · ${fmtBytes(sent)} of ${fmtBytes(total)}${r.li.dataset.resumedFrom ? ` (resumed at ${fmtBytes(Number(r.li.dataset.resumedFrom))})` : ''}`;
        },
        onAfterHead: (offset) => { r.li.dataset.resumedFrom = String(offset); },
      });
      r.bar.value = r.bar.max;
      r.li.dataset.state = 'done';
      if (done.asset) r.li.dataset.asset = done.asset;
      r.text.textContent = `${item.kind} · ${fmtBytes(item.file.size)} stored${r.li.dataset.resumedFrom ? ` (resumed at ${fmtBytes(Number(r.li.dataset.resumedFrom))})` : ''}`;
      r.button.remove();
      this.onUploaded(item);
    } catch (e) {
      r.li.dataset.state = 'failed';
      r.text.textContent = `failed: ${errorText(e.originalResponse ? { detail: e.originalResponse.getBody() } : e)}`;
      r.text.className = 'error';
      r.button.remove();
    }
  }

  /** The frames of one camera folder, a few at a time, under one bar. */
  async uploadSequence(camera, frames) {
    frames.sort((a, b) => a.name.localeCompare(b.name));
    const total = frames.reduce((s, f) => s + f.file.size, 0);
    const r = this.row(`${camera}/ (${frames.length} frames)`, total);
    r.li.dataset.kind = 'image-sequence';
    r.li.dataset.state = 'uploading';
    if (!frames[0].cameraId) r.text.textContent = `no camera named ${camera} in this take: frames are stored without one`;
    const sent = new Map();
    let doneCount = 0;
    let failed = 0;
    let paused = false;
    let wake = null;
    r.button.disabled = false;
    r.button.onclick = () => {
      paused = !paused;
      r.button.textContent = paused ? 'Resume' : 'Pause';
      r.li.dataset.state = paused ? 'paused' : 'uploading';
      for (const f of frames) if (f.upload && !f.finished) { if (paused) f.upload.abort(); else f.upload.start(); }
      if (!paused && wake) wake();
    };
    const show = () => {
      const bytes = [...sent.values()].reduce((a, b) => a + b, 0);
      r.bar.value = bytes;
      r.text.textContent = `${doneCount} of ${frames.length} frames · ${fmtBytes(bytes)} of ${fmtBytes(total)}${failed ? ` · ${failed} failed` : ''}`;
    };
    let next = 0;
    const worker = async () => {
      while (next < frames.length) {
        while (paused) await new Promise((res) => { wake = res; });
        const f = frames[next++];
        try {
          await this.startTus(f, { onProgress: (s) => { sent.set(f.name, s); show(); } });
          f.finished = true;
          sent.set(f.name, f.file.size);
          doneCount++;
        } catch { failed++; }
        show();
      }
    };
    await Promise.all(Array.from({ length: FRAME_CONCURRENCY }, worker));
    r.li.dataset.state = failed ? 'failed' : 'done';
    r.button.remove();
    show();
    this.onUploaded({ kind: 'image-sequence', camera });
  }
}
