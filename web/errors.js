// Messages a person reads: every failure from the API, and every uncaught error, becomes a
// toast in the corner (never a silent no-op). Toasts carry data-toast="error|info" for tests.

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

/** Show a message; errors stay until dismissed, information fades after a few seconds. */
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
  if (kind !== 'error') setTimeout(() => item.remove(), ms);
  return item;
}

/** An error as a toast; `what` says what the user was doing ("saving the labels"). */
export function showError(err, what = '') {
  if (err && err.name === 'AbortError') return null; // a request we dropped on purpose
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

export function installGlobalHandlers() {
  window.addEventListener('unhandledrejection', (e) => {
    e.preventDefault();
    showError(e.reason);
  });
  window.addEventListener('error', (e) => {
    if (e.error) showError(e.error);
  });
}
