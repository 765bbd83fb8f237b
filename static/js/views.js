// Camera views: a frame-accurate image-sequence player (frames fetched around the playhead and
// decoded off the main thread) and an HTML5 video kept on the clock. Each view shows which frame
// it is displaying in `data-frame` (and the frame the clock asks for in `data-wanted`).

import { getBlob } from './api.js';
import { h } from './dom.js';

/** Frame fetches shared by all views, most urgent first. */
class FetchQueue {
  constructor(limit) { this.limit = limit; this.active = 0; this.waiting = []; }
  push(job) {
    this.waiting.push(job);
    // Pump once after the current task, so that the wanted frames of every view, pushed
    // together, go before any view's prefetching.
    if (!this.scheduled) { this.scheduled = true; queueMicrotask(() => { this.scheduled = false; this.pump(); }); }
  }
  pump() {
    while (this.active < this.limit && this.waiting.length) {
      this.waiting.sort((a, b) => a.priority() - b.priority());
      const job = this.waiting.shift();
      if (job.cancelled()) continue;
      this.active++;
      job.run().finally(() => { this.active--; this.pump(); });
    }
  }
}
const queue = new FetchQueue(8);

const AHEAD = 24;   // frames prefetched in the direction of play
const BEHIND = 4;
const KEEP = 60;    // decoded frames kept either side of the playhead

export class ImageSequenceView {
  constructor(view, clock) {
    this.view = view;
    this.clock = clock;
    this.frames = view.frames || [];
    this.cache = new Map(); // frame → ImageBitmap | 'loading'
    this.shown = -1;
    this.canvas = h('canvas', { width: 640, height: 480, role: 'img', 'aria-label': `Camera ${view.name}` });
    this.ctx = this.canvas.getContext('2d');
    this.el = h('figure', { class: 'view', dataset: { view: view.name, kind: 'images', frame: '-1', wanted: '0' } },
      this.canvas, h('figcaption', { class: 'label' }, view.name));
    this.unsub = clock.on(() => this.update());
    this.firstFrame = new Promise((resolve) => { this.resolveFirst = resolve; });
    this.update();
  }

  index(t) { return Math.max(0, Math.min(this.frames.length - 1, this.clock.frameAt(t))); }

  update() {
    if (!this.frames.length) return;
    const want = this.index(this.clock.time);
    this.el.dataset.wanted = String(want);
    const bitmap = this.cache.get(want);
    if (bitmap && bitmap !== 'loading') this.draw(want, bitmap);
    else this.load(want);
    // No prefetching before the first frame is up: the first frames of all views go first.
    if (this.shown < 0) return;
    const dir = this.clock.rate < 0 ? -1 : 1;
    for (let i = 1; i <= AHEAD; i++) this.load(want + dir * i);
    for (let i = 1; i <= BEHIND; i++) this.load(want - dir * i);
    for (const [f, b] of this.cache) {
      if (Math.abs(f - want) > KEEP) { if (b !== 'loading') b.close(); this.cache.delete(f); }
    }
  }

  load(f) {
    if (f < 0 || f >= this.frames.length || this.cache.has(f)) return;
    this.cache.set(f, 'loading');
    queue.push({
      priority: () => Math.abs(f - this.index(this.clock.time)),
      cancelled: () => {
        const far = Math.abs(f - this.index(this.clock.time)) > KEEP;
        if (far || this.disposed) this.cache.delete(f);
        return far || this.disposed;
      },
      run: async () => {
        try {
          const blob = await getBlob(`assets/${this.frames[f]}/content`);
          const bitmap = await createImageBitmap(blob);
          if (this.disposed) { bitmap.close(); return; }
          this.cache.set(f, bitmap);
          const want = this.index(this.clock.time);
          // Show it if it is the wanted frame, or nearer to it than what is shown.
          if (f === want || (this.cache.get(want) === 'loading' && Math.abs(f - want) < Math.abs(this.shown - want))) this.draw(f, bitmap);
        } catch (e) {
          this.cache.delete(f);
          this.el.dataset.error = String(e.message || e);
        }
      },
    });
  }

  draw(f, bitmap) {
    if (this.canvas.width !== bitmap.width || this.canvas.height !== bitmap.height) {
      this.canvas.width = bitmap.width;
      this.canvas.height = bitmap.height;
    }
    this.ctx.drawImage(bitmap, 0, 0);
    this.shown = f;
    this.el.dataset.frame = String(f);
    if (this.resolveFirst && f === this.index(this.clock.time)) {
      this.resolveFirst();
      this.resolveFirst = null;
      setTimeout(() => this.update(), 0); // now prefetch around it
    }
  }

  dispose() {
    this.disposed = true;
    this.unsub();
    for (const b of this.cache.values()) if (b !== 'loading') b.close();
    this.cache.clear();
  }
}

export class VideoView {
  constructor(view, clock) {
    this.view = view;
    this.clock = clock;
    this.video = h('video', { muted: true, playsInline: true, preload: 'auto', 'aria-label': `Camera ${view.name}` });
    this.video.muted = true;
    this.el = h('figure', { class: 'view', dataset: { view: view.name, kind: 'video', frame: '-1', wanted: '0' } },
      this.video, h('figcaption', { class: 'label' }, `${view.name} · video`));
    this.firstFrame = this.start().catch((e) => {
      this.el.dataset.error = String(e.message || e);
      this.el.append(h('p', { class: 'error' }, this.el.dataset.error));
    });
    this.unsub = clock.on(() => this.sync());
  }

  async start() {
    const blob = await getBlob(`assets/${this.view.video}/content`);
    this.url = URL.createObjectURL(blob);
    this.video.src = this.url;
    await new Promise((resolve, reject) => {
      this.video.addEventListener('loadeddata', resolve, { once: true });
      this.video.addEventListener('error', () => reject(new Error(`the browser cannot play ${this.view.name}`)), { once: true });
    });
    const onFrame = (_now, meta) => {
      if (this.disposed) return;
      // While paused, the last finished seek says which frame is shown (below): after quick steps,
      // a callback can still arrive for a frame composited before that seek finished.
      if (!this.video.paused || this.el.dataset.frame === '-1') {
        this.el.dataset.frame = String(Math.floor(meta.mediaTime * this.clock.fps + 1e-3));
      }
      this.video.requestVideoFrameCallback(onFrame);
    };
    if (this.video.requestVideoFrameCallback) this.video.requestVideoFrameCallback(onFrame);
    // Once a paused seek is done, the frame shown is the one at currentTime (and a seek that lands
    // on the frame already presented need not present a new one, so no frame callback follows).
    this.video.addEventListener('seeked', () => {
      if (this.disposed || !this.video.paused || this.video.seeking) return;
      this.el.dataset.frame = String(Math.floor(this.video.currentTime * this.clock.fps + 1e-3));
    });
    this.sync();
  }

  sync() {
    const c = this.clock;
    const v = this.video;
    this.el.dataset.wanted = String(c.frame);
    if (!this.url || v.readyState < 1) return;
    if (c.playing && c.rate > 0) {
      v.playbackRate = c.rate;
      if (v.paused) v.play().catch(() => {});
      if (Math.abs(v.currentTime - c.time) > 0.15) v.currentTime = c.time;
    } else {
      // Pausing always seeks, so that a 'seeked' says which frame is shown once playing stops.
      const wasPlaying = !v.paused;
      if (wasPlaying) v.pause();
      // The middle of the frame, so that decoding lands on it.
      const target = (c.frame + 0.5) / c.fps;
      if (wasPlaying || Math.abs(v.currentTime - target) > 0.25 / c.fps) v.currentTime = target;
    }
  }

  dispose() {
    this.disposed = true;
    this.unsub();
    this.video.removeAttribute('src');
    if (this.url) URL.revokeObjectURL(this.url);
  }
}
