// The app's entry: token entry, access mode, and the hash router dispatching to a page.

import { probeAccess, setToken, token } from './api.js';
import { current } from './router.js';
import { mount, h, errorText } from './dom.js';
import { renderList } from './browser.js';
import { renderTake, prefetchTake } from './take.js';
import { renderSearch } from './query.js';

const main = document.getElementById('main');
const banner = document.getElementById('banner');
let access = { canRead: false, canWrite: false };
let page = null; // the current page's { dispose() }

async function refreshAccess() {
  const state = document.getElementById('token-state');
  try {
    access = await probeAccess();
  } catch (e) {
    access = { canRead: false, canWrite: false };
    state.textContent = `server not answering: ${errorText(e)}`;
    return;
  }
  document.getElementById('token-input').value = token();
  state.textContent = access.token === 'valid' ? `signed in (${access.scope})`
    : access.token === 'invalid' ? 'token refused' : 'no token';
  document.body.classList.toggle('read-only', !access.canWrite);
  if (!access.canRead) {
    banner.hidden = false;
    banner.textContent = 'This archive needs an API token: enter one above (orchesis admin token create prints one).';
  } else if (!access.canWrite) {
    banner.hidden = false;
    banner.textContent = access.token === 'valid'
      ? 'Read-only: this token has the read scope only.'
      : 'Read-only: browsing anonymously. Enter a token with the upload scope to add or change recordings.';
  } else {
    banner.hidden = true;
  }
}

async function route() {
  if (page && page.dispose) page.dispose();
  page = null;
  const { parts, params } = current();
  const section = parts[0] || 'takes';
  for (const a of document.querySelectorAll('[data-nav]')) {
    if (a.dataset.nav === section) a.setAttribute('aria-current', 'page'); else a.removeAttribute('aria-current');
  }
  if (!access.canRead) {
    mount(main, h('h1', {}, 'Orchesis'), h('p', {}, 'Enter an API token to open the archive.'));
    return;
  }
  try {
    if (section === 'takes' && parts[1]) page = await renderTake(main, parts[1], params, access);
    else if (section === 'search') page = await renderSearch(main, params, access);
    else page = await renderList(main, section, params, access);
  } catch (e) {
    mount(main, h('h1', {}, 'Something went wrong'), h('p', { class: 'error', role: 'alert' }, errorText(e)));
  }
}

document.getElementById('token-form').addEventListener('submit', async (ev) => {
  ev.preventDefault();
  setToken(document.getElementById('token-input').value.trim());
  await refreshAccess();
  route();
});
document.getElementById('token-forget').addEventListener('click', async () => {
  setToken('');
  await refreshAccess();
  route();
});
window.addEventListener('hashchange', () => route());

// A take's media is the slowest answer the take page waits for: ask now, beside the access check.
{
  const { parts, params } = current();
  if (parts[0] === 'takes' && parts[1] && token()) prefetchTake(parts[1], params);
}
await refreshAccess();
await route();
