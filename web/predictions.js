// Whole-run predictions of the compared models, for the plots and the comparison table.
// The server computes them in the background (202 + progress) and caches them; the page polls,
// shows progress, and keeps them as one Float32Array of (frames x 20) per model.

import { getPredictions } from './api.js';
import { showError } from './errors.js';
import { invalidate } from './render.js';
import { notify, state, subscribe } from './state.js';

export const OUTPUTS = 20; // 10 steer then 10 motor
let controller = null;

/** Row `frame` of a prediction as {steer, motor} views, or null where there is no moment. */
export function predictionAt(pred, frame) {
  if (!pred || !pred.valid || !pred.valid[frame]) return null;
  const row = pred.values.subarray(frame * OUTPUTS, (frame + 1) * OUTPUTS);
  return { steer: row.subarray(0, 10), motor: row.subarray(10, 20) };
}

function pack(values) {
  const n = values.length;
  const out = new Float32Array(n * OUTPUTS);
  const valid = new Uint8Array(n);
  values.forEach((row, i) => {
    if (!row) return;
    out.set(row, i * OUTPUTS);
    valid[i] = 1;
  });
  return { values: out, valid };
}

async function loadOne(run, model, signal) {
  const entry = { status: 'computing', progress: 0, values: null, valid: null, error: null };
  state.predictions.set(model, entry);
  notify('predictions');
  try {
    const data = await getPredictions(run, model, {
      signal,
      onProgress: (p) => { entry.progress = p; notify('predictions'); },
    });
    Object.assign(entry, pack(data.values), { status: 'ready', progress: 1, labelsVersion: data.labels_version });
  } catch (err) {
    if (err.name === 'AbortError') return;
    Object.assign(entry, { status: 'error', error: err.message });
    showError(err, `computing the predictions of ${model}`);
  }
  if (state.run === run) {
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

export function initPredictions() {
  subscribe(['run', 'chosen'], reloadPredictions);
}
