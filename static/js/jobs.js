// The jobs of a take with live progress: listed from `GET /jobs?take=`, each running or queued job
// followed over its Server-Sent Events until it ends. New jobs (an import queues a notate job) are
// found by listing again while anything is active.

import { getJson, followJob, postJson } from './api.js';
import { h, mount, errorText } from './dom.js';

export class JobsPanel {
  constructor(takeId, { onFinished, canWrite } = {}) {
    this.takeId = takeId;
    this.onFinished = onFinished || (() => {});
    this.canWrite = canWrite;
    this.jobs = new Map();
    this.followed = new Set();
    this.abort = new AbortController();
    this.list = h('ul', { class: 'jobs', 'aria-live': 'polite', 'aria-label': 'Jobs of this take' });
    this.el = h('section', { class: 'panel', 'aria-labelledby': 'jobs-h' }, h('h2', { id: 'jobs-h' }, 'Jobs'), this.list);
    this.refresh();
  }

  /** Lists again soon (after an upload finished, say) and keeps listing while jobs are active. */
  poke() {
    clearTimeout(this.timer);
    this.timer = setTimeout(() => this.refresh(), 300);
  }

  async refresh() {
    if (this.disposed) return;
    try {
      const jobs = await getJson(`jobs?take=${this.takeId}&limit=200`);
      for (const j of jobs) this.set(j);
    } catch (e) {
      mount(this.list, h('li', { class: 'error' }, errorText(e)));
      return;
    }
    this.render();
    const active = [...this.jobs.values()].some((j) => j.state === 'queued' || j.state === 'running');
    clearTimeout(this.timer);
    if (active || this.keepPolling) this.timer = setTimeout(() => this.refresh(), active ? 1000 : 3000);
  }

  set(job) {
    const old = this.jobs.get(job.id);
    this.jobs.set(job.id, job);
    const live = job.state === 'queued' || job.state === 'running';
    if (live && !this.followed.has(job.id)) {
      this.followed.add(job.id);
      followJob(job.id, (type, j) => { this.set(j); this.render(); }, this.abort.signal)
        .catch(() => {})
        .finally(() => { this.followed.delete(job.id); this.poke(); });
    }
    if (old && old.state !== job.state && !live) this.onFinished(job);
  }

  render() {
    const jobs = [...this.jobs.values()].sort((a, b) => a.created_at - b.created_at);
    if (!jobs.length) { mount(this.list, h('li', { class: 'muted' }, 'No jobs yet. Uploads of mocap files and calibrations start them.')); return; }
    mount(this.list, jobs.map((j) => {
      const p = j.progress || {};
      const pct = p.total > 0 ? p.done / p.total : (j.state === 'succeeded' ? 1 : null);
      return h('li', { dataset: { job: j.id, kind: j.kind, state: j.state } },
        h('strong', {}, j.kind), ' ', h('span', { class: `state-${j.state}` }, j.state),
        p.stage ? h('span', { class: 'muted' }, ` · ${p.stage}`) : null,
        p.message ? h('span', { class: 'muted' }, ` · ${p.message}`) : null,
        h('progress', { max: 1, value: pct === null ? undefined : pct, 'aria-label': `${j.kind} progress` }),
        j.last_error ? h('div', { class: 'error' }, j.last_error) : null,
        this.canWrite && ['failed', 'dead', 'cancelled'].includes(j.state)
          ? h('button', { class: 'secondary', onclick: async () => { await postJson(`jobs/${j.id}/retry`, {}); this.poke(); } }, 'Retry') : null);
    }));
  }

  dispose() { this.disposed = true; clearTimeout(this.timer); this.abort.abort(); }
}
