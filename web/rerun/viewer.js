// The Rerun web viewer as the page embeds it: our own host page for the wasm viewer that the
// API serves (no Google Fonts, no analytics script, nothing from another origin), pointed at a
// recording the API streams. It is opened in a same-origin iframe, so the page drives it
// directly through `window.multinetRerun`: `open(url)` shows another recording without
// reloading the 43 MB viewer, `seek(frame)` moves Rerun's time cursor, `onSeek(fn)` hears
// the cursor moved in Rerun (a click or drag in its time panel), `state()` reads it back.

import { activeTime, closeAll, follow, PAUSED, setTimeCursor } from './control.js';

const TIMELINE = 'frame';
const ECHO_MS = 1000; // a time_update this soon after our own seek to it is that seek's echo

const own = window.location.origin;
const note = document.querySelector('[data-rerun-note]');
const listeners = new Set();
let handle = null;
let timeline = TIMELINE;
let wanted = null; // the frame the page last asked for
let sent = { frame: null, at: 0 };
// A recording opens at its own first frame, and Rerun reports that as a time update; until the
// page's frame is applied to it, time updates are Rerun's start, not a person's seek.
let accepting = true;
let acceptBy = 0; // ...or, should the page's frame never be reached (out of range), after this
const ACCEPT_WITHIN_MS = 5000;
// A recording is announced (`recording_open`) before its data arrives, and a time change sent
// in between is refused with an error in the console: hold seeks until its first time update
// (Rerun's own start), or this long should none come.
let loading = false;
const LOADING_MS = 10000;

function holdSeeks() {
  accepting = wanted === null;
  acceptBy = performance.now() + ACCEPT_WITHIN_MS;
}

/**
 * Send no request to another origin: the viewer's usage analytics (tel.rerun.io, which the
 * web viewer has no switch for) and anything else it might ask for. Such a request is answered
 * here with a 403 that never went out, which the viewer takes quietly (a rejected fetch would
 * print an error in the console). The page's Content-Security-Policy refuses them as well.
 */
function keepRequestsHome() {
  const fetchHere = window.fetch.bind(window);
  window.fetch = (input, init) => {
    const url = new URL(input instanceof Request ? input.url : String(input), window.location.href);
    if (url.origin !== own && url.protocol !== 'data:' && url.protocol !== 'blob:') {
      const refused = new Response(null, { status: 403, statusText: 'not sent: off this machine' });
      // a made Response has url '': the viewer's HTTP client (reqwest) parses it and throws
      // "url parse" (seen with 0.47), so it says which request it answers
      Object.defineProperty(refused, 'url', { value: url.href });
      return Promise.resolve(refused);
    }
    return fetchHere(input, init);
  };
  if (navigator.sendBeacon) navigator.sendBeacon = () => false;
}

function absolute(url) { return new URL(url, window.location.href).toString(); }

function control(bytes) {
  if (!handle) return Promise.resolve(null);
  try {
    return handle.viewer_control(bytes).catch(() => null); // NOT_FOUND until data arrives
  } catch {
    return Promise.resolve(null);
  }
}

const RETRY_MS = 200;
const RETRIES = 50; // 10 s: a seek is looked at again until Rerun's cursor shows it

async function applySeek(tries = 0) {
  if (wanted === null || !handle || loading) return;
  const frame = wanted;
  sent = { frame, at: performance.now() };
  await control(setTimeCursor(TIMELINE, frame, PAUSED));
  // the cursor may not have moved yet (its data still arriving): look again, and ask again
  setTimeout(() => {
    if (wanted !== frame || loading || tries >= RETRIES) return; // a newer seek took over
    const now = window.multinetRerun.state();
    if (!now || now.timeline !== TIMELINE || now.time !== frame) applySeek(tries + 1);
  }, RETRY_MS);
}

// a live stream (`?follow=1`) keeps showing its newest frame once its data arrives
const following = new URLSearchParams(window.location.search).get('follow') === '1';

function loaded() {
  if (!loading) return;
  loading = false;
  if (following && wanted === null) control(follow());
  applySeek();
}

function onViewerEvent(json) {
  let e;
  try { e = JSON.parse(json); } catch { return; }
  if (e.type === 'timeline_change') timeline = e.timeline;
  if (e.type === 'recording_open') { // a new recording starts where the page is, once loaded
    holdSeeks();
    loading = true;
    setTimeout(loaded, LOADING_MS);
  }
  if (e.type === 'time_update' && loading) loaded();
  if (e.type !== 'time_update' || timeline !== TIMELINE) return;
  const frame = Math.round(Number(e.time));
  if (!Number.isFinite(frame)) return;
  if (!accepting) {
    accepting = frame === wanted || performance.now() > acceptBy;
    return;
  }
  if (frame === sent.frame && performance.now() - sent.at < ECHO_MS) return;
  for (const fn of listeners) fn(frame);
}

async function loadScript(src) {
  await new Promise((resolve, reject) => {
    const s = document.createElement('script');
    s.src = src;
    s.onload = resolve;
    s.onerror = () => reject(new Error(`could not load ${src}`));
    document.head.append(s);
  });
}

async function start() {
  keepRequestsHome();
  const query = new URLSearchParams(window.location.search);
  const files = await (await fetch('/api/v1/rerun/viewer')).json();
  // the no-modules build declares `let wasm_bindgen` at the top of a classic script: a global
  // binding every script and module sees, though not a property of `window`
  await loadScript(files.script);
  /* global wasm_bindgen */
  await wasm_bindgen({ module_or_path: files.wasm });
  handle = new wasm_bindgen.WebHandle({
    url: query.getAll('url').map(absolute),
    render_backend: query.get('renderer') || 'webgl',
    hide_welcome_screen: true,
    check_for_updates_on_startup: false,
    enable_history: false,
    persist: false,
    notebook: false,
    on_viewer_event: onViewerEvent,
  });
  await handle.start(document.getElementById('rerun-canvas'));
  document.body.dataset.rerunState = 'ready';
}

const ready = start().catch((err) => {
  document.body.dataset.rerunState = 'failed';
  note.textContent = `The Rerun viewer could not start: ${err.message || err}`;
  throw err;
});

window.multinetRerun = {
  ready,
  /** Show another recording (closing what is shown) without reloading the viewer. */
  async open(url) {
    await ready;
    holdSeeks();
    await control(closeAll());
    handle.add_receiver(absolute(url));
  },
  /** Move Rerun's time cursor to this frame (and pause its own playback). */
  seek(frame) {
    wanted = Math.round(frame);
    applySeek();
  },
  onSeek(fn) { listeners.add(fn); },
  offSeek(fn) { listeners.delete(fn); },
  /** The active recording's time cursor: {storeId, timeline, time, playState} or null. */
  state() { return handle ? activeTime(handle.viewer_state()) : null; },
};
