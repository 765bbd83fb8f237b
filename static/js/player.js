// The one clock of the take page. Every view (camera images or video, 3D skeleton, staff) reads
// `clock.time` in its own render and says which frame it shows; nothing else keeps time.

export class Clock {
  /** @param {{fps: number, duration: number}} o seconds */
  constructor({ fps, duration }) {
    this.fps = fps;
    this.duration = duration;
    this.time = 0;
    this.rate = 1;          // negative plays backwards (J)
    this.playing = false;
    this.loop = null;       // { from, to } seconds, or null
    this.looping = false;
    this.listeners = new Set();
    this.last = null;
    this.raf = 0;
    this.tick = this.tick.bind(this);
  }

  /** The frame index at a time: the frame whose interval [f/fps, (f+1)/fps) holds it. */
  frameAt(t) {
    return Math.max(0, Math.min(this.frameCount() - 1, Math.floor(t * this.fps + 1e-6)));
  }
  frameCount() { return Math.max(1, Math.round(this.duration * this.fps)); }
  get frame() { return this.frameAt(this.time); }

  on(fn) { this.listeners.add(fn); return () => this.listeners.delete(fn); }
  emit() { for (const fn of this.listeners) fn(this); }

  seek(t) {
    const [lo, hi] = this.bounds();
    this.time = Math.max(lo, Math.min(hi, t));
    this.emit();
  }
  /** Seeks to the start of frame `f` (exactly on the grid, so every view agrees). */
  seekFrame(f) { this.seek(Math.max(0, Math.min(this.frameCount() - 1, f)) / this.fps); }
  step(n) { this.pause(); this.seekFrame(this.frame + n); }

  bounds() {
    const end = Math.max(0, (this.frameCount() - 1) / this.fps);
    if (this.looping && this.loop) return [this.loop.from, Math.min(end, this.loop.to)];
    return [0, end];
  }

  play(rate = this.rate) {
    this.rate = rate;
    if (this.playing) { this.emit(); return; }
    const [lo, hi] = this.bounds();
    if (rate > 0 && this.time >= hi) this.time = lo;
    if (rate < 0 && this.time <= lo) this.time = hi;
    this.playing = true;
    this.last = null;
    this.raf = requestAnimationFrame(this.tick);
    this.emit();
  }
  pause() {
    if (!this.playing) return;
    this.playing = false;
    cancelAnimationFrame(this.raf);
    // Land on a frame boundary, so that a paused page shows one frame in every view.
    this.time = this.frame / this.fps;
    this.emit();
  }
  toggle() { if (this.playing) this.pause(); else this.play(Math.abs(this.rate) || 1); }

  tick(now) {
    if (!this.playing) return;
    if (this.last !== null) {
      const dt = ((now - this.last) / 1000) * this.rate;
      let t = this.time + dt;
      const [lo, hi] = this.bounds();
      if (t > hi || t < lo) {
        if (this.looping) t = this.rate > 0 ? lo + (t - hi) : hi - (lo - t);
        else { this.time = t > hi ? hi : lo; this.playing = false; this.emit(); return; }
        t = Math.max(lo, Math.min(hi, t));
      }
      this.time = t;
      this.emit();
    }
    this.last = now;
    this.raf = requestAnimationFrame(this.tick);
  }

  dispose() { this.playing = false; cancelAnimationFrame(this.raf); this.listeners.clear(); }
}

/**
 * Keyboard control on the page: space play/pause, ←/→ one frame, J/K/L (J plays backwards and
 * faster each press, K pauses, L forwards and faster each press). Ignored while typing in a field.
 */
export function bindKeys(clock) {
  const onKey = (ev) => {
    const t = ev.target;
    if (t && (t.isContentEditable || ['INPUT', 'TEXTAREA', 'SELECT'].includes(t.tagName)) && t.type !== 'range') return;
    if (ev.ctrlKey || ev.metaKey || ev.altKey) return;
    const k = ev.key;
    if (k === ' ') { ev.preventDefault(); clock.toggle(); }
    else if (k === 'ArrowRight') { ev.preventDefault(); clock.step(1); }
    else if (k === 'ArrowLeft') { ev.preventDefault(); clock.step(-1); }
    else if (k === 'k' || k === 'K') clock.pause();
    else if (k === 'l' || k === 'L') clock.play(clock.playing && clock.rate > 0 ? Math.min(8, clock.rate * 2) : 1);
    else if (k === 'j' || k === 'J') clock.play(clock.playing && clock.rate < 0 ? Math.max(-8, clock.rate * 2) : -1);
    else return;
  };
  document.addEventListener('keydown', onKey);
  return () => document.removeEventListener('keydown', onKey);
}
