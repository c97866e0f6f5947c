// Messages a person reads: every failure from the API, and every uncaught error, becomes a
// toast in the corner (never a silent no-op). Toasts carry data-toast="error|info|notice" for
// tests. A server that does not answer is one banner (body[data-offline]), not a toast per
// failed request; it goes away by itself when the server answers again (api.js retries).

import { onConnection } from './api.js';

const MAX_TOASTS = 5;

function container() {
  let box = document.getElementById('toasts');
  if (!box) {
    box = document.createElement('div');
    box.id = 'toasts';
    box.setAttribute('role', 'status');
    box.setAttribute('aria-live', 'polite');
    document.body.append(box);
  }
  return box;
}

/** Show a message; errors (and ms: 0) stay until dismissed, information fades after a few seconds. */
export function toast(message, { kind = 'info', title = '', ms = 5000 } = {}) {
  const box = container();
  const item = document.createElement('div');
  item.className = `toast toast-${kind}`;
  item.dataset.toast = kind;
  if (title) {
    const h = document.createElement('strong');
    h.textContent = title;
    item.append(h);
  }
  const p = document.createElement('span');
  p.textContent = message;
  item.append(p);
  const close = document.createElement('button');
  close.type = 'button';
  close.className = 'toast-close';
  close.setAttribute('aria-label', 'dismiss');
  close.textContent = '×';
  close.addEventListener('click', () => item.remove());
  item.append(close);
  box.append(item);
  while (box.children.length > MAX_TOASTS) box.firstElementChild.remove();
  if (kind !== 'error' && ms > 0) setTimeout(() => item.remove(), ms);
  return item;
}

/** An error as a toast; `what` says what the user was doing ("saving the labels"). */
export function showError(err, what = '') {
  if (err && err.name === 'AbortError') return null; // a request we dropped on purpose
  if (err && err.offline) return offlineBanner(); // said once, by the banner
  const message = (err && err.message) || String(err);
  return toast(message, { kind: 'error', title: what ? `Failed ${what}` : 'Error' });
}

/** Run an async action and show its failure; resolves to undefined on failure. */
export async function guarded(what, fn) {
  try {
    return await fn();
  } catch (err) {
    showError(err, what);
    return undefined;
  }
}

/** The page's one "server offline" state: a banner while the server does not answer. */
function offlineBanner() {
  let banner = document.getElementById('offline');
  if (!banner) {
    banner = document.createElement('div');
    banner.id = 'offline';
    banner.setAttribute('role', 'alert');
    banner.textContent = 'The server does not answer (is multinet-view serve running?). '
      + 'Retrying every second; the page catches up by itself when it is back.';
    document.body.prepend(banner);
  }
  banner.hidden = false;
  document.body.dataset.offline = 'true';
  return banner;
}

function showConnection(online) {
  if (!online) { offlineBanner(); return; }
  const banner = document.getElementById('offline');
  if (banner) banner.hidden = true;
  delete document.body.dataset.offline;
  toast('the server answers again', { kind: 'info', ms: 2500 });
}

export function installGlobalHandlers() {
  onConnection(showConnection);
  window.addEventListener('unhandledrejection', (e) => {
    e.preventDefault();
    showError(e.reason);
  });
  window.addEventListener('error', (e) => {
    if (e.error) showError(e.error);
  });
}
