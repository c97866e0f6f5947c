// Counterfactual modes at the playhead: the first ticked model's 10-step path under EVERY
// behavioral mode it knows, drawn on the left camera image at t, each in its mode's colour (the
// server's, from viewer/palette.py), the recorded (effective) mode's path solid and thick, the
// others dashed. Turned on by the "every mode" toggle, which also shows the mode-sensitivity
// lane (sensitivity-lane.js). Paths and distances are the server's (multinet/counterfactual.py):
// one request at a time, latest playhead wins, cached per frame.

import { getCounterfactual } from './api.js';
import { showError } from './errors.js';
import { MIN_PATH_PX, drawPath, setOverlay } from './moment.js';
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
  getCounterfactual(state.run, frame, counterfactualModel(), MIN_PATH_PX)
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
  const others = entries.filter(([, p]) => !p.recorded);
  g.save();
  g.lineJoin = 'round';
  g.lineCap = 'butt';
  // the recorded mode's path first, wide and solid; the other modes on top of it, dashed with
  // interleaved dashes (mode k's dashes fill mode k+1's gaps), so paths that lie on top of each
  // other alternate colours along the line instead of hiding each other
  for (const [, path] of entries.filter(([, p]) => p.recorded)) {
    drawPath(g, path.pixels, sx, sy, 'rgba(255,255,255,0.85)', 7);
    drawPath(g, path.pixels, sx, sy, path.color, 4.5);
  }
  const dash = 6;
  others.forEach(([, path], k) => {
    g.setLineDash([dash, dash * (others.length - 1) || dash]);
    g.lineDashOffset = -k * dash;
    drawPath(g, path.pixels, sx, sy, path.color, 2.5);
  });
  g.setLineDash([]);
  const labels = endLabels(g, entries, sx, sy);
  g.restore();
  const el = root;
  el.dataset.frame = String(data.frame);
  el.dataset.modes = entries.map(([m]) => m).join(',');
  el.dataset.recorded = data.recorded || '';
  el.dataset.sensitivity = String(data.sensitivity_m);
  el.dataset.scale = String(data.scale || 1);
  el.dataset.labels = JSON.stringify(labels);
}

/**
 * Each mode's name at its path's end, stacked apart where the ends meet (the modes often end
 * within a few pixels): the boxes drawn, as [mode, x, y, w, h] in canvas pixels.
 */
function endLabels(g, entries, sx, sy) {
  g.font = '600 11px system-ui, sans-serif';
  g.textBaseline = 'middle';
  const boxes = [];
  const ends = entries.map(([mode, path]) => {
    const last = [...path.pixels].reverse().find(Boolean);
    return last ? { mode, color: path.color, x: last[0] * sx, y: last[1] * sy } : null;
  }).filter(Boolean).sort((a, b) => a.y - b.y);
  for (const e of ends) {
    const w = g.measureText(e.mode).width + 8;
    const h = 15;
    let x = Math.min(Math.max(2, e.x + 6), g.canvas.width - w - 2);
    let y = Math.min(Math.max(2, e.y - h / 2), g.canvas.height - h - 2);
    for (const b of boxes) { // below the box it would overlap
      if (x < b[1] + b[3] && b[1] < x + w && y < b[2] + b[4] && b[2] < y + h) y = b[2] + b[4] + 2;
    }
    g.fillStyle = 'rgba(27,31,36,0.78)';
    g.fillRect(x, y, w, h);
    g.fillStyle = e.color;
    g.fillRect(x, y, 3, h);
    g.fillStyle = '#fff';
    g.fillText(e.mode, x + 5, y + h / 2);
    boxes.push([e.mode, Math.round(x), Math.round(y), Math.round(w), h]);
  }
  return boxes;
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
