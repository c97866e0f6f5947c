// The page's one shared state: which run and moment are shown, what is loaded for it, and who
// wants to know when it changes. Views subscribe to keys; nothing else holds global state.

const listeners = new Map(); // key -> Set(fn)

export const state = {
  runs: [], // RunSummary[]
  run: null, // name of the open run
  detail: null, // RunDetail of the open run
  signals: null, // {steer, motor, behavioral, operation, ...} (typed arrays where numeric)
  frames: 0,
  frame: 0, // the playhead
  labels: null, // Labels (version, edits, segments)
  models: [], // ModelInfo[]
  chosen: [], // names of the models compared and drawn
  predictions: new Map(), // model -> what predictions.js keeps of the server's aligned answer
  split: 'val', // the moments Compare scores: 'val' (the paper's validation split), 'train', 'all'
  selection: null, // {start, stop} frames [start, stop) picked on the timeline
  playing: false,
  speed: 1, // playback speed, a multiple of the run's frame rate (0.25 to 4)
  counterfactual: false, // draw every mode's path and the mode-sensitivity lane (counterfactual.js)
  scores: null, // the server's latest /scores answer for the open run (Compare; marker lanes)
  hover: null, // the frame under the pointer in a plot: the crosshair plots and timeline share
  plotLayout: { panels: ['steer', 'motor'], steps: [1], fit: false, hide: [] }, // plot-layout.js
  sensitivity: null, // the server's mode sensitivity of the open run for the first model (sensitivity.js)
};

/** Change some keys and tell their subscribers (once per key, after all are set). */
export function update(patch) {
  const changed = [];
  for (const [key, value] of Object.entries(patch)) {
    if (state[key] !== value) {
      state[key] = value;
      changed.push(key);
    }
  }
  for (const key of changed) notify(key);
}

/** Tell subscribers of `key` that it changed in place (a Map, an array). */
export function notify(key) {
  for (const fn of listeners.get(key) || []) fn(state[key], state);
}

export function subscribe(keys, fn) {
  for (const key of [].concat(keys)) {
    if (!listeners.has(key)) listeners.set(key, new Set());
    listeners.get(key).add(fn);
  }
}

export const clampFrame = (i) => Math.max(0, Math.min(state.frames - 1, Math.round(i) || 0));

/** Move the playhead (the one place that does). */
export function seek(frame) {
  if (!state.frames) return;
  update({ frame: clampFrame(frame) });
}

/** The mode names of the open run. */
export const modeNames = () =>
  (state.signals && state.signals.behavioral_names) || ['direct', 'follow', 'furtive'];
