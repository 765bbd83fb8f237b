// Debian's Chromium driven by playwright-core: headless, a fresh empty profile, no network but
// loopback (any other request is blocked and recorded), every console error recorded.

import { chromium } from 'playwright-core';
import { mkdtempSync, rmSync } from 'node:fs';
import { tmpdir } from 'node:os';
import { join } from 'node:path';

export const FLAGS = ['--no-sandbox', '--disable-gpu', '--disable-background-networking', '--disable-component-update',
  '--disable-sync', '--no-first-run', '--disable-quic'];

export async function openBrowser({ viewport = { width: 1400, height: 1000 } } = {}) {
  const profile = mkdtempSync(join(tmpdir(), 'orchesis-chromium-'));
  const context = await chromium.launchPersistentContext(profile, {
    executablePath: process.env.CHROMIUM || '/usr/bin/chromium',
    headless: true,
    args: FLAGS,
    viewport,
    acceptDownloads: true,
  });
  const offsite = [];
  const consoleErrors = [];
  await context.route('**/*', (route) => {
    const u = new URL(route.request().url());
    if (u.hostname === '127.0.0.1' || u.hostname === 'localhost' || u.hostname === '[::1]') return route.fallback();
    offsite.push(u.href);
    return route.abort('blockedbyclient');
  });
  const watch = (page) => {
    page.on('console', (msg) => {
      if (msg.type() !== 'error') return;
      const where = msg.location() && msg.location().url;
      consoleErrors.push({ text: msg.text(), url: where || '' });
    });
    page.on('pageerror', (e) => consoleErrors.push({ text: `uncaught: ${e.message}`, url: '' }));
  };
  context.on('page', watch);
  for (const p of context.pages()) watch(p);
  return {
    context, offsite, consoleErrors,
    async close() { await context.close(); rmSync(profile, { recursive: true, force: true }); },
  };
}
