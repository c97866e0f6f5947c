// The embedded viewers: Rerun (the whole run, with predictions) and viser (the moment in 3D),
// in iframes that follow the open run and, for viser, the playhead. They load only when their
// panel is opened (Rerun's viewer is a 43 MB wasm), and the page tells the server what to show
// at most a few times a second, the latest selection winning.

import { getViews, selectView } from './api.js';
import { showError } from './errors.js';
import { state, subscribe } from './state.js';

const SELECT_EVERY_MS = 300;
// The server shows a new run in Rerun on a fresh gRPC stream (a new URL, `generation` bumped),
// first without predictions and again once they are ready, in the background: so the page
// re-reads where the viewer is and reloads the iframe when its URL changed.
const FOLLOW_EVERY_MS = 2000;
let following = null;
let followFailed = false;
let root;
let info = null;
let opened = false;
let timer = null;
let inFlight = false;
let again = false;
let lastSent = '';

export class ViewsError extends Error {
  constructor(message) {
    super(message);
    this.name = 'ViewsError';
  }
}

/** Rerun's URL with renderer=webgl: WebGPU is not there in a headless or GPU-less browser. */
export function rerunUrl(url) {
  const u = new URL(url, window.location.href);
  if (!u.searchParams.has('renderer')) u.searchParams.set('renderer', 'webgl');
  return u.toString();
}

function pane(name, viewer, url) {
  const box = root.querySelector(`[data-view="${name}"]`);
  const note = box.querySelector('[data-view-note]');
  let frame = box.querySelector('iframe');
  if (!viewer || !viewer.available) {
    if (frame) frame.remove();
    note.textContent = `${name === 'rerun' ? 'Rerun' : 'viser'} is not available: ${(viewer && viewer.reason) || 'no reason given'}`;
    box.dataset.available = 'false';
    return;
  }
  box.dataset.available = 'true';
  note.textContent = '';
  if (frame && frame.dataset.src === url) return;
  // a new iframe, made while its panel is visible: the Rerun viewer sizes its canvas once, at start
  if (frame) frame.remove();
  frame = document.createElement('iframe');
  frame.title = name === 'rerun' ? 'Rerun viewer' : 'viser 3D scene';
  frame.dataset.src = url;
  frame.src = url;
  box.append(frame);
}

async function open() {
  opened = true;
  try {
    info = await getViews();
  } catch (err) {
    showError(err, 'asking where the Rerun and viser viewers are');
    return;
  }
  if (info.rerun && info.rerun.url) pane('rerun', info.rerun, rerunUrl(info.rerun.url));
  else pane('rerun', info.rerun, '');
  pane('viser', info.viser, info.viser && info.viser.url);
  scheduleSelect();
  if (!following) following = setInterval(followRerun, FOLLOW_EVERY_MS);
}

/** Reload the Rerun pane when the server moved it to another stream (another run shown). */
async function followRerun() {
  let views;
  try {
    views = await getViews();
  } catch (err) {
    if (!followFailed) showError(err, 'following the Rerun viewer');
    followFailed = true;
    return;
  }
  followFailed = false;
  if (views.rerun && views.rerun.available && views.rerun.url) {
    pane('rerun', views.rerun, rerunUrl(views.rerun.url));
    root.dataset.rerunGeneration = String(views.rerun.generation ?? '');
  }
}

function scheduleSelect() {
  if (!opened || !state.run || timer) return;
  timer = setTimeout(sendSelect, SELECT_EVERY_MS);
}

async function sendSelect() {
  timer = null;
  if (inFlight) { again = true; return; }
  const selection = { run: state.run, frame: state.frame, models: state.chosen };
  const key = JSON.stringify(selection);
  if (key === lastSent) return;
  inFlight = true;
  try {
    await selectView(selection);
    lastSent = key;
    root.dataset.selected = key;
  } catch (err) {
    showError(err, 'showing this moment in Rerun and viser');
    lastSent = key; // do not repeat a refused selection on every frame
  } finally {
    inFlight = false;
    if (again) { again = false; scheduleSelect(); }
  }
}

export function initViews(el) {
  root = el;
  const details = root.closest('details') || root;
  details.addEventListener('toggle', () => {
    if (!details.open) return;
    // browsers pause off-screen cross-origin frames, and Rerun starts painting only when seen
    details.scrollIntoView({ block: 'start', behavior: 'smooth' });
    if (!opened) open();
  });
  if (details.open) open();
  subscribe(['run', 'frame', 'chosen'], scheduleSelect);
}
