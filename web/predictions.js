// Whole-run predictions of the compared models, as the server aligned them, for the plots and the
// moment view. The server computes them in the background (202 + progress) and caches them; the
// page polls, shows progress, and keeps what it sent: the values (frames x 20, moment t's 10 steer
// then 10 motor), the `offsets` that place value k of moment t at frame t + offsets[k], and the
// per-moment `error` and `split`. The page adds offsets; it never derives the alignment itself.
// A prediction that failed keeps the server's reason (shown once, by Compare and the plots).
// Progressive: the page asks for the frames around the playhead first (a window, renewed at every
// poll, so a seek moves it); while the rest computes, the frames done so far are drawn.

import { getPredictions } from './api.js';
import { invalidate } from './render.js';
import { notify, state, subscribe } from './state.js';

export const STEPS = 10; // values per signal in a moment
export const OUTPUTS = 2 * STEPS; // 10 steer then 10 motor

export class PredictionsError extends Error {
  constructor(message) {
    super(message);
    this.name = 'PredictionsError';
  }
}

/**
 * The server's 200 answer as the page keeps it: typed arrays, `valid[t]` where moment t has
 * values, `error[t]` NaN where the server sent null. A malformed answer throws (it is shown as the
 * model's error) rather than being drawn one frame off.
 */
export function packPredictions(data) {
  if (!data || !Array.isArray(data.values)) throw new PredictionsError('the predictions answer has no values');
  const offsets = data.offsets;
  if (!Array.isArray(offsets) || offsets.length !== STEPS || !offsets.every(Number.isInteger)) {
    throw new PredictionsError(`the predictions answer needs ${STEPS} integer offsets, got ${JSON.stringify(offsets)}`);
  }
  const n = data.values.length;
  const values = new Float32Array(n * OUTPUTS);
  const valid = new Uint8Array(n);
  data.values.forEach((row, t) => {
    if (!row) return;
    if (row.length !== OUTPUTS) throw new PredictionsError(`moment ${t} has ${row.length} values, not ${OUTPUTS}`);
    values.set(row, t * OUTPUTS);
    valid[t] = 1;
  });
  const error = new Float64Array(n).fill(NaN);
  (data.error || []).forEach((e, t) => { if (t < n && e !== null && Number.isFinite(e)) error[t] = e; });
  const split = Array.from({ length: n }, (_, t) => (data.split && data.split[t]) || null);
  return {
    values, valid, error, split, offsets: Int32Array.from(offsets),
    stride: Number.isInteger(data.stride) ? data.stride : offsets[0],
    labelsVersion: data.labels_version,
  };
}

/** Row `t` of a prediction as {steer, motor} views, or null where there is no moment. */
export function predictionAt(pred, t) {
  if (!pred || !pred.valid || !(t >= 0 && t < pred.valid.length) || !pred.valid[t]) return null;
  const row = pred.values.subarray(t * OUTPUTS, (t + 1) * OUTPUTS);
  return { steer: row.subarray(0, STEPS), motor: row.subarray(STEPS, OUTPUTS) };
}

/** Moment t's forecast placed on the frames it belongs to: {frames, steer, motor}, or null. */
export function forecastAt(pred, t) {
  const p = predictionAt(pred, t);
  if (!p) return null;
  return { frames: Array.from(pred.offsets, (o) => t + o), steer: p.steer, motor: p.motor };
}

/**
 * The value that step `step` of some moment predicts for `frame` (the moment at
 * frame - offsets[step]), or null: what a plot draws at that frame for that step.
 */
export function valueForFrame(pred, key, step, frame) {
  if (!pred || !pred.offsets) return null;
  const t = frame - pred.offsets[step];
  if (!(t >= 0 && t < pred.valid.length) || !pred.valid[t]) return null;
  // indexed, not sliced: the plots ask this for every frame of the window on every paint
  return pred.values[t * OUTPUTS + (key === 'motor' ? STEPS : 0) + step];
}

/** Whether a prediction has values to draw: ready, or computing with some frames done. */
export const drawable = (pred) => Boolean(pred && pred.valid && (pred.status === 'ready' || pred.status === 'computing'));

export const WINDOW = 60; // frames either side of the playhead predicted first (2 s at 30 Hz)

/** The frames to ask for first: the playhead's neighbourhood. */
export const windowAround = (frame, frames) => ({
  start: Math.max(0, frame - WINDOW),
  stop: Math.max(1, Math.min(frames || frame + WINDOW + 1, frame + WINDOW + 1)),
});

/**
 * Merge a 202's window (frames start..stop-1, null where not done yet) into `entry`, which keeps
 * the whole run's arrays so frames done earlier stay drawn after a seek.
 */
export function mergeWindow(entry, win, frames) {
  if (!win || !Array.isArray(win.values) || !Array.isArray(win.offsets) || win.offsets.length !== STEPS) return false;
  if (!entry.valid || entry.valid.length !== frames) {
    Object.assign(entry, {
      values: new Float32Array(frames * OUTPUTS), valid: new Uint8Array(frames),
      offsets: Int32Array.from(win.offsets), stride: win.stride,
    });
  }
  let added = 0;
  win.values.forEach((row, k) => {
    const t = win.start + k;
    if (!row || row.length !== OUTPUTS || t >= frames || entry.valid[t]) return;
    entry.values.set(row, t * OUTPUTS);
    entry.valid[t] = 1;
    added += 1;
  });
  return added > 0;
}

let controller = null;

async function loadOne(run, model, signal) {
  const entry = { status: 'computing', progress: 0, values: null, valid: null, error: null, reason: null };
  state.predictions.set(model, entry);
  notify('predictions');
  try {
    const data = await getPredictions(run, model, {
      signal,
      everyMs: 250,
      window: () => windowAround(state.frame, state.frames),
      onProgress: (p, body) => {
        entry.progress = p;
        if (state.run === run && mergeWindow(entry, body && body.window, state.frames)) invalidate();
        notify('predictions');
      },
    });
    Object.assign(entry, packPredictions(data), { status: 'ready', progress: 1 });
  } catch (err) {
    if (err.name === 'AbortError') return;
    // shown once, where the predictions are used (Compare's status, the plots), not as a toast
    Object.assign(entry, { status: 'error', reason: err.message });
  }
  if (state.run === run && state.predictions.get(model) === entry) {
    notify('predictions');
    invalidate();
  }
}

/** (Re)load the predictions of every chosen model for the open run. */
export function reloadPredictions() {
  if (controller) controller.abort();
  controller = new AbortController();
  state.predictions = new Map();
  notify('predictions');
  if (!state.run) return;
  for (const model of state.chosen) loadOne(state.run, model, controller.signal);
}

/** The chosen models whose prediction failed, with the server's reason. */
export const failedPredictions = () =>
  state.chosen
    .map((name) => ({ name, p: state.predictions.get(name) }))
    .filter(({ p }) => p && p.status === 'error')
    .map(({ name, p }) => ({ name, reason: p.reason }));

export function initPredictions() {
  subscribe(['run', 'chosen'], reloadPredictions);
}
