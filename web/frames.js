// Camera frames for the moment view, decoupled from the playhead.
//
// Scrubbing moves the playhead at display rate; frames arrive when they arrive. The cache keeps
// decoded ImageBitmaps (decoding happens off the main thread), loads at most a few at a time,
// nearest the playhead first, and drops requests that the playhead has left behind (aborting
// them in flight), so a fast drag never queues hundreds of stale images. A frame the server did
// not answer for (offline) is asked again when the server is back; one it refused (404) is not.

import { frameUrl, markOnline, offlineError, onReconnect } from './api.js';

const CAMERAS = ['left', 'right'];
const MAX_IN_FLIGHT = 6;
const AHEAD = 24; // frames prefetched after the playhead
const BEHIND = 8; // and before it
const STALE = 48; // an in-flight request this far from the playhead is aborted
const CAPACITY = 800; // bitmaps kept (168x94: ~63 kB each)

export class FrameCacheError extends Error {
  constructor(message) {
    super(message);
    this.name = 'FrameCacheError';
  }
}

export class FrameCache {
  constructor({ onLoad, onError } = {}) {
    this.run = null;
    this.frames = 0;
    this.bitmaps = new Map(); // key -> ImageBitmap (insertion order = age, for eviction)
    this.inFlight = new Map(); // key -> {controller, index}
    this.failed = new Set();
    this.center = 0;
    this.onLoad = onLoad || (() => {});
    this.onError = onError || (() => {});
    this.loaded = 0;
    this.aborted = 0;
    this.unanswered = new Set(); // keys that failed because the server did not answer
    this.ahead = AHEAD;
    this.stride = 1; // while playing faster than the server serves: every stride-th moment
    this.loadMs = 40; // a running average of one frame's fetch and decode
    onReconnect(() => this.retry());
  }

  /** The server is back: forget the frames it did not answer for and load what is near. */
  retry() {
    for (const key of this.unanswered) this.failed.delete(key);
    this.unanswered.clear();
    this.pump();
  }

  open(run, frames) {
    for (const { controller } of this.inFlight.values()) controller.abort();
    for (const bmp of this.bitmaps.values()) bmp.close();
    this.inFlight.clear();
    this.bitmaps.clear();
    this.failed.clear();
    this.unanswered.clear();
    this.run = run;
    this.frames = frames;
  }

  /** Whether (index, camera) is loaded (without refreshing its age). */
  has(index, camera) {
    return this.bitmaps.has(`${index}/${camera}`);
  }

  /** The frames prefetched after the playhead: more while playing fast (moment.js sets it). */
  setLookahead(frames) {
    this.ahead = Math.max(AHEAD, Math.round(frames));
  }

  /** Prefetch every `stride`-th moment only (its t-1 and t images): playback sets it. */
  setStride(stride) {
    this.stride = Math.max(1, Math.round(stride) || 1);
  }

  /** Images a second the cache can fetch and decode now (its requests in parallel). */
  throughput() {
    return (MAX_IN_FLIGHT * 1000) / Math.max(1, this.loadMs);
  }

  /** The bitmap for (index, camera), or null when it is not loaded yet. */
  get(index, camera) {
    const key = `${index}/${camera}`;
    const bmp = this.bitmaps.get(key);
    if (bmp) { // refresh its age
      this.bitmaps.delete(key);
      this.bitmaps.set(key, bmp);
    }
    return bmp || null;
  }

  /** The loaded frame nearest `index` (within `reach`), to show while the exact one loads. */
  nearest(index, camera, reach = 12) {
    for (let d = 0; d <= reach; d += 1) {
      const a = this.get(index - d, camera);
      if (a) return { bitmap: a, index: index - d };
      const b = d ? this.get(index + d, camera) : null;
      if (b) return { bitmap: b, index: index + d };
    }
    return null;
  }

  /** The playhead moved: drop what is now stale and load what is near, nearest first. */
  focus(index) {
    if (!this.run) return;
    this.center = index;
    for (const [key, req] of this.inFlight) {
      const d = req.index - index;
      if (d < -STALE || d > Math.max(STALE, this.ahead + BEHIND)) {
        req.controller.abort();
        this.inFlight.delete(key);
        this.aborted += 1;
      }
    }
    this.pump();
  }

  wanted() {
    const out = [];
    const c = this.center;
    const push = (i) => {
      if (i < 0 || i >= this.frames) return;
      for (const cam of CAMERAS) out.push([i, cam]);
    };
    push(c);
    push(c - 1); // t-1 of the moment
    if (this.stride > 1) { // the moments playback will show: a fixed grid, so none is wasted
      const s = this.stride;
      const reach = Math.max(this.ahead, 4 * s);
      for (let g = Math.ceil((c + 1) / s) * s; g <= c + reach; g += s) { push(g); push(g - 1); }
      return out;
    }
    for (let d = 1; d <= this.ahead; d += 1) {
      push(c + d);
      if (d <= BEHIND && this.ahead === AHEAD) push(c - 1 - d); // playing fast: ahead only
    }
    return out;
  }

  pump() {
    for (const [index, camera] of this.wanted()) {
      if (this.inFlight.size >= MAX_IN_FLIGHT) return;
      const key = `${index}/${camera}`;
      if (this.bitmaps.has(key) || this.inFlight.has(key) || this.failed.has(key)) continue;
      this.load(index, camera, key);
    }
  }

  async load(index, camera, key) {
    const controller = new AbortController();
    const run = this.run;
    const t0 = performance.now();
    this.inFlight.set(key, { controller, index });
    try {
      let r;
      try {
        r = await fetch(frameUrl(run, index, camera), { signal: controller.signal });
      } catch (err) {
        if (err.name === 'AbortError') throw err;
        this.unanswered.add(key);
        throw offlineError(`frame ${index} (${camera}) of ${run}`);
      }
      markOnline();
      if (!r.ok) throw new FrameCacheError(`frame ${index} (${camera}) of ${run}: ${r.status} ${r.statusText}`);
      const bitmap = await createImageBitmap(await r.blob());
      if (run !== this.run) { bitmap.close(); return; }
      this.bitmaps.set(key, bitmap);
      this.loaded += 1;
      this.loadMs = 0.8 * this.loadMs + 0.2 * (performance.now() - t0);
      this.evict();
      this.onLoad(index, camera);
    } catch (err) {
      if (err.name === 'AbortError') return;
      if (run === this.run) {
        this.failed.add(key);
        this.onError(err);
      }
    } finally {
      if (this.inFlight.get(key)?.controller === controller) this.inFlight.delete(key);
      if (run === this.run) this.pump();
    }
  }

  evict() {
    while (this.bitmaps.size > CAPACITY) {
      const [key, bmp] = this.bitmaps.entries().next().value;
      bmp.close();
      this.bitmaps.delete(key);
    }
  }
}
