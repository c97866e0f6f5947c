// The mode sensitivity of the open run for the first ticked model (the model "every mode"
// draws), as the server sent it: GET /runs/{run}/sensitivity, metres between the modes' 10th-step
// positions per frame (multinet/counterfactual.py). Asked once per (run, model) while something
// shows it, the timeline's lane (with "every mode") or the plot panel's sensitivity plot, and
// kept in `state.sensitivity` ({run, model, status, progress, data, reason}), so both draw the
// one answer. The server answers 202 with progress while it computes: the status says so.

import { getSensitivity } from './api.js';
import { counterfactualModel } from './counterfactual.js';
import { notify, state, subscribe, update } from './state.js';

let controller = null;

/** Whether anything on the page shows the sensitivity now. */
const wanted = () => Boolean(state.run && counterfactualModel()
  && (state.counterfactual || state.plotLayout.panels.includes('sensitivity')));

function load() {
  if (!wanted()) {
    if (controller) controller.abort();
    controller = null;
    if (state.sensitivity) update({ sensitivity: null });
    return;
  }
  const run = state.run;
  const model = counterfactualModel();
  const now = state.sensitivity;
  if (now && now.run === run && now.model === model) return;
  if (controller) controller.abort();
  controller = new AbortController();
  const entry = { run, model, status: 'computing', progress: 0, data: null, reason: null };
  update({ sensitivity: entry });
  getSensitivity(run, model, {
    signal: controller.signal,
    onProgress: (p) => {
      if (state.sensitivity !== entry) return;
      entry.progress = p;
      notify('sensitivity');
    },
  })
    .then((data) => {
      if (state.sensitivity === entry) update({ sensitivity: { ...entry, status: 'ready', progress: 1, data } });
    })
    .catch((err) => {
      if (err.name === 'AbortError' || state.sensitivity !== entry) return;
      update({ sensitivity: { ...entry, status: 'error', reason: err.message } });
    });
}

export function initSensitivity() {
  subscribe(['run', 'chosen', 'counterfactual', 'plotLayout'], load);
  load();
}
