// The Laban staff: the server's SVG (`GET /motions/{id}/score.svg`) with an overlay drawn from the
// score JSON: one target per symbol (click to seek there; matched symbols highlighted) and the
// playhead, a line moving up the staff with the clock. `data-frame` is the frame the playhead's
// height stands for, read back from where the line was drawn.

import { getJson, getText } from './api.js';
import { h } from './dom.js';

// The staff's geometry, as crates/laban/src/svg.rs draws it.
const BEAT_PX = 36;
const COL_PX = 26;
const MARGIN = 40;
const FOOT_PX = 90;
const NS = 'http://www.w3.org/2000/svg';

function svgEl(tag, attrs) {
  const el = document.createElementNS(NS, tag);
  for (const [k, v] of Object.entries(attrs)) el.setAttribute(k, String(v));
  return el;
}

export class StaffView {
  /** @param highlights [{part, start_beat, dur_beats}] symbols to mark (from a search hit) */
  constructor(motion, clock, highlights = []) {
    this.motion = motion;
    this.clock = clock;
    this.highlights = highlights;
    this.el = h('div', { class: 'staff', tabindex: '0', role: 'group', dataset: { frame: '-1', wanted: '0' },
      'aria-label': 'Labanotation staff, read upwards. Click a symbol to go to it; with the staff focused, ↑ and ↓ go to the next and previous symbol.',
      onkeydown: (ev) => this.key(ev) });
    this.ready = this.load().catch((e) => {
      this.el.append(h('p', { class: 'error' }, `The score could not be shown: ${e.message || e}`));
    });
  }

  async load() {
    const [svgText, score] = await Promise.all([
      getText(`motions/${this.motion.id}/score.svg`),
      getJson(`motions/${this.motion.id}/score.json`),
    ]);
    this.score = score;
    const doc = new DOMParser().parseFromString(svgText, 'image/svg+xml');
    const svg = document.importNode(doc.documentElement, true);
    svg.setAttribute('aria-hidden', 'true');
    const width = Number(svg.getAttribute('width'));
    const height = Number(svg.getAttribute('height'));
    this.beats = (height - MARGIN - FOOT_PX) / BEAT_PX;
    this.y0 = MARGIN + this.beats * BEAT_PX;
    this.beatMs = 60000 / score.tempo.bpm;
    // The targets are for the pointer; the keyboard walks the same symbols with ↑/↓ (600
    // buttons in the tab order would bury everything after the staff).
    const overlay = svgEl('svg', { class: 'overlay', width, height, viewBox: `0 0 ${width} ${height}`, 'aria-hidden': 'true' });
    const columns = score.columns.length ? score.columns : ['left_support', 'right_support'];
    this.rects = [];
    // Holds after direction signs, and only over their circle, so that neither hides the other.
    const ordered = [...score.symbols.filter((s) => s.kind !== 'hold'), ...score.symbols.filter((s) => s.kind === 'hold')];
    for (const sym of ordered) {
      const i = columns.indexOf(sym.part);
      if (i < 0) continue;
      const hold = sym.kind === 'hold';
      const bottom = this.y(sym.start_beat);
      const r = svgEl('rect', {
        class: 'sym', x: MARGIN + i * COL_PX,
        y: hold ? bottom - 12 : this.y(sym.start_beat + sym.dur_beats),
        width: COL_PX, height: hold ? 12 : sym.dur_beats * BEAT_PX,
      });
      r.dataset.part = sym.part;
      r.dataset.kind = sym.kind;
      r.dataset.startBeat = String(sym.start_beat);
      r.dataset.tStart = String(sym.t_start_ms);
      r.append(svgEl('title', {}));
      r.firstChild.textContent = `${sym.part}: ${sym.dir} ${sym.level}, ${sym.dur_beats} beat(s) from ${(sym.t_start_ms / 1000).toFixed(2)} s`;
      r.addEventListener('click', () => { this.clock.pause(); this.clock.seek(sym.t_start_ms / 1000); });
      overlay.append(r);
      this.rects.push(r);
    }
    this.playhead = svgEl('line', { class: 'playhead', x1: MARGIN - 20, x2: width - MARGIN + 20, y1: this.y0, y2: this.y0 });
    overlay.append(this.playhead);
    // Both drawings scale together to the column's width (never above their own size).
    for (const el of [svg, overlay]) { el.style.width = '100%'; el.style.height = 'auto'; }
    this.width = width;
    this.wrap = h('div', { class: 'wrap', style: `max-width: ${width}px` }, svg, overlay);
    this.el.append(this.wrap);
    this.setHighlights(this.highlights);
    this.unsub = this.clock.on(() => this.update());
    this.update(true);
  }

  y(beat) { return this.y0 - beat * BEAT_PX; }

  /** ↑/↓: the next or previous symbol start (any column). */
  key(ev) {
    if (!this.score || (ev.key !== 'ArrowUp' && ev.key !== 'ArrowDown')) return;
    ev.preventDefault();
    const now = this.clock.time * 1000 + 0.5;
    const starts = [...new Set(this.score.symbols.map((s) => s.t_start_ms))].sort((a, b) => a - b);
    const t = ev.key === 'ArrowUp' ? starts.find((s) => s > now + 1) : [...starts].reverse().find((s) => s < now - 1);
    if (t === undefined) return;
    this.clock.pause();
    this.clock.seek(t / 1000);
  }

  setHighlights(list) {
    this.highlights = list;
    if (!this.rects) return;
    const key = (p, b) => `${p}@${Number(b).toFixed(3)}`;
    const want = new Set(list.map((s) => key(s.part, s.start_beat)));
    for (const r of this.rects) r.classList.toggle('hl', want.has(key(r.dataset.part, r.dataset.startBeat)));
  }

  update(scroll = false) {
    const t = this.clock.time;
    const beat = (t * 1000) / this.beatMs;
    const y = this.y(Math.min(beat, this.beats));
    this.playhead.setAttribute('y1', y);
    this.playhead.setAttribute('y2', y);
    // Read the frame back from the drawn line, so the test checks what is on screen.
    const drawnY = Number(this.playhead.getAttribute('y1'));
    const drawnT = (((this.y0 - drawnY) / BEAT_PX) * this.beatMs) / 1000;
    this.el.dataset.frame = String(this.clock.frameAt(drawnT));
    this.el.dataset.wanted = String(this.clock.frame);
    const px = y * (this.wrap.clientWidth / this.width || 1);
    const top = this.el.scrollTop;
    const view = this.el.clientHeight;
    if (scroll || px < top + 20 || px > top + view - 20) this.el.scrollTop = Math.max(0, px - view * 0.6);
  }

  dispose() { if (this.unsub) this.unsub(); }
}
