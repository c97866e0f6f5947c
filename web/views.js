// The embedded viewers: Rerun (the whole run, with predictions) and viser (the moment in 3D),
// in iframes that follow the open run and the playhead. They load only when their panel is
// opened (Rerun's viewer is a 43 MB wasm), and the page tells the server what to show at most a
// few times a second, the latest selection winning.
//
// Rerun's pane is our own page (web/rerun/) on this server's origin, so the page drives it
// directly: a new run is opened in the running viewer (no reload), the playhead moves Rerun's
// time cursor at once, and a seek made in Rerun's time panel moves the playhead (one time cursor).

import { getViews, selectView } from './api.js';
import { showError } from './errors.js';
import { seek, state, subscribe } from './state.js';

const SELECT_EVERY_MS = 300;
// The server shows a new run in Rerun as a new recording (a new URL, `generation` bumped),
// first without predictions and again once they are ready, in the background: so the page
// re-reads where the recording is and opens it in the viewer when its URL changed.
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

/** The recording a Rerun pane URL points at (its `url` parameter), or null. */
export function recordingOf(url) {
  return new URL(url, window.location.href).searchParams.get('url');
}

/** The viewer inside the Rerun pane, once its page has loaded (same origin: a direct handle). */
function rerunViewer() {
  const frame = root && root.querySelector('[data-view="rerun"] iframe');
  try {
    return (frame && frame.contentWindow && frame.contentWindow.multinetRerun) || null;
  } catch {
    return null;
  }
}

function followRerunSeeks(frame) {
  frame.addEventListener('load', () => {
    const viewer = rerunViewer();
    if (!viewer) return;
    viewer.onSeek((f) => {
      root.dataset.rerunSeek = String(f);
      seek(f);
    });
    viewer.ready.then(() => viewer.seek(state.frame), () => {});
  });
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
  const running = name === 'rerun' && frame && rerunViewer();
  const recording = name === 'rerun' && recordingOf(url);
  if (running && recording) { // the same viewer, another recording: no 43 MB reload
    frame.dataset.src = url;
    running.open(recording).catch((err) => showError(err, 'opening the run in Rerun'));
    return;
  }
  // a new iframe, made while its panel is visible: the Rerun viewer sizes its canvas once, at start
  if (frame) frame.remove();
  frame = document.createElement('iframe');
  frame.title = name === 'rerun' ? 'Rerun viewer' : 'viser 3D scene';
  frame.dataset.src = url;
  if (name === 'rerun') followRerunSeeks(frame);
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

/** Open the new recording when the server moved Rerun to another one (another run shown). */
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

/** The playhead moved: Rerun's time cursor follows at once (viser follows the selection). */
function followPlayhead() {
  const viewer = rerunViewer();
  if (viewer) viewer.seek(state.frame);
}

function scheduleSelect() {
  if (!opened || !state.run || timer) return;
  timer = setTimeout(sendSelect, SELECT_EVERY_MS);
}

async function sendSelect() {
  timer = null;
  if (inFlight) { again = true; return; }
  const selection = { run: state.run, frame: state.frame, models: state.chosen, counterfactual: state.counterfactual };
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
    // browsers pause off-screen frames, and Rerun starts painting only when seen
    details.scrollIntoView({ block: 'start', behavior: 'smooth' });
    if (!opened) open();
  });
  if (details.open) open();
  subscribe(['run', 'frame', 'chosen', 'counterfactual'], scheduleSelect);
  subscribe('frame', followPlayhead);
}
