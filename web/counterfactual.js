// Counterfactual modes at the playhead: the first ticked model's 10-step path under EVERY
// behavioral mode it knows, drawn on the left camera image at t, each in its mode's colour (the
// server's, from viewer/palette.py), the recorded (effective) mode's path solid and thick, the
// others dashed. Turned on by the "every mode" toggle, which also shows the mode-sensitivity
// lane (sensitivity-lane.js). Paths and distances are the server's (multinet/counterfactual.py):
// one request at a time, latest playhead wins, cached per frame.

import { getCounterfactual } from './api.js';
import { showError } from './errors.js';
import { drawPath, setOverlay } from './moment.js';
import { invalidate } from './render.js';
import { state, subscribe, update } from './state.js';

const CACHE = 2000;
const NEAR = 3; // frames: while the exact one loads, a neighbour's paths stand in

let root; // the status element: its data- attributes are the browser tests' hooks
const cache = new Map(); // frame -> answer (or {error})
let cacheFor = '';
let inFlight = null;
let wanted = null;

/** The model whose modes are shown: the first ticked one. */
export const counterfactualModel = () => state.chosen[0] || null;

const keyNow = () => `${state.run}|${counterfactualModel()}`;

function request(frame) {
  if (!state.counterfactual || !state.run || !counterfactualModel()) return;
  if (keyNow() !== cacheFor) { cache.clear(); cacheFor = keyNow(); }
  if (cache.has(frame)) return;
  if (inFlight !== null) { wanted = frame; return; }
  inFlight = frame;
  const key = cacheFor;
  getCounterfactual(state.run, frame, counterfactualModel())
    .then((data) => {
      if (key !== cacheFor) return;
      cache.set(frame, data);
      if (cache.size > CACHE) cache.delete(cache.keys().next().value);
      if (Math.abs(frame - state.frame) <= NEAR) { invalidate(); say(); }
    })
    .catch((err) => {
      if (key !== cacheFor) return;
      cache.set(frame, { error: err.message });
      if (frame === state.frame) say();
      if (err.status !== 404 && err.status !== 422) showError(err, 'loading the counterfactual paths');
    })
    .finally(() => {
      inFlight = null;
      const next = wanted;
      wanted = null;
      if (next !== null && next !== frame) request(next);
      else if (state.frame !== frame) request(state.frame);
    });
}

function current(frame) {
  if (!state.counterfactual || keyNow() !== cacheFor) return null;
  for (let d = 0; d <= NEAR; d += 1) {
    for (const f of d ? [frame - d, frame + d] : [frame]) {
      const c = cache.get(f);
      if (c && !c.error) return c;
    }
  }
  return null;
}

function draw(g, data, sx, sy) {
  const entries = Object.entries(data.paths);
  g.save();
  g.lineJoin = 'round';
  g.lineCap = 'round';
  // the recorded mode's path first, wide and solid; the other modes on top of it, thin and
  // dashed, so a mode that ends close to the recorded one still shows
  for (const [, path] of entries.filter(([, p]) => p.recorded)) {
    drawPath(g, path.pixels, sx, sy, 'rgba(255,255,255,0.85)', 7);
    drawPath(g, path.pixels, sx, sy, path.color, 4.5);
  }
  g.setLineDash([5, 3]);
  for (const [, path] of entries.filter(([, p]) => !p.recorded)) {
    drawPath(g, path.pixels, sx, sy, path.color, 1.5);
  }
  g.restore();
  const el = root;
  el.dataset.frame = String(data.frame);
  el.dataset.modes = entries.map(([m]) => m).join(',');
  el.dataset.recorded = data.recorded || '';
  el.dataset.sensitivity = String(data.sensitivity_m);
}

/** The line under the timeline: which model, how far apart its modes end here, or why nothing
 * shows (the lane's summary of the whole run sits beside it). */
function say() {
  const text = document.querySelector('[data-counterfactual-text]'); // under the timeline
  const model = counterfactualModel();
  text.title = '';
  if (!state.counterfactual) { text.textContent = ''; delete root.dataset.state; return; }
  if (!model) { text.textContent = 'tick a model in Compare to see it under every mode'; root.dataset.state = 'no-model'; return; }
  const c = cache.get(state.frame);
  if (!c) { text.textContent = `${model} under every mode: loading…`; root.dataset.state = 'loading'; return; }
  if (c.error) { text.textContent = c.error; root.dataset.state = 'error'; return; }
  root.dataset.state = 'drawn';
  const apart = c.changes_nothing
    ? `under ${c.threshold_m} m apart here: the mode changes nothing`
    : `${c.sensitivity_m.toFixed(3)} m apart at step 10 here`;
  text.title = `${model}: ${c.modes.map((m) => (m === c.recorded ? `${m} (recorded)` : m)).join(', ')}; ${apart}`;
  text.replaceChildren(`${model}: `, ...c.modes.flatMap((m) => {
    const sw = document.createElement('i');
    sw.className = 'swatch';
    sw.style.background = c.colors[m];
    return [sw, m === c.recorded ? `${m} (recorded, solid) ` : `${m} `];
  }), `· ${apart}`);
}

export function initCounterfactual(moment) {
  root = moment.querySelector('[data-counterfactual]');
  const toggle = moment.querySelector('[data-counterfactual-toggle]');
  toggle.checked = state.counterfactual;
  toggle.addEventListener('change', () => update({ counterfactual: toggle.checked }));
  setOverlay({ current, draw });
  subscribe('frame', (frame) => { request(frame); say(); });
  subscribe('labels', forgetCounterfactuals); // an edit may change which mode is the recorded one
  subscribe(['run', 'chosen', 'counterfactual'], () => {
    toggle.checked = state.counterfactual;
    request(state.frame);
    say();
    invalidate();
  });
}

/** Labels were edited: which path is the recorded one may have changed. */
function forgetCounterfactuals() {
  cache.clear();
  request(state.frame);
}
