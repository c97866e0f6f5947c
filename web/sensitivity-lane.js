// The mode-sensitivity lane under the timeline: for the first ticked model, how far apart its
// behavioral modes take the car at the 10th step at every frame (the server's metres,
// multinet/counterfactual.py), darker where the modes differ more, pale grey where the mode
// changes nothing (under the server's threshold). Shown with the "every mode" toggle; a click
// moves the playhead. A model whose modes never differ is named: "this model ignores the mode".
// The answer is the one sensitivity.js keeps: the plot panel's sensitivity plot draws it too.

import { counterfactualModel } from './counterfactual.js';
import { addPainter, invalidate } from './render.js';
import { seek, state, subscribe } from './state.js';

const HEIGHT = 14;
const QUIET = '#e4e7eb'; // the mode changes nothing here
const INK = [27, 31, 36]; // the page's text colour: darker = the modes further apart

let canvas;
let label;
let lane = null; // the server's answer drawn now (`laneFor`: its run, model and status)
let laneFor = '';
let band = null; // offscreen drawing of the lane

const keyNow = () => `${state.run}|${counterfactualModel()}`;

function resize() {
  const dpr = window.devicePixelRatio || 1;
  canvas.width = Math.round(canvas.clientWidth * dpr);
  canvas.height = Math.round(HEIGHT * dpr);
  band = null;
  invalidate();
}

function drawBand() {
  const off = document.createElement('canvas');
  off.width = canvas.width;
  off.height = canvas.height;
  if (!lane) return off;
  const g = off.getContext('2d');
  const n = lane.frames;
  const values = lane.max_m.map((v) => v || 0);
  const top = Math.max(...values, 1e-9);
  for (let i = 0; i < n; i += 1) {
    const x0 = Math.floor((i / n) * off.width);
    const x1 = Math.max(Math.floor(((i + 1) / n) * off.width), x0 + 1);
    if (lane.changes_nothing[i]) g.fillStyle = QUIET;
    else g.fillStyle = `rgba(${INK.join(',')},${(0.2 + 0.8 * (values[i] / top)).toFixed(3)})`;
    g.fillRect(x0, 0, x1 - x0, off.height);
  }
  return off;
}

function paint() {
  if (!canvas || canvas.hidden) return;
  const g = canvas.getContext('2d');
  if (!band) band = drawBand();
  g.clearRect(0, 0, canvas.width, canvas.height);
  g.drawImage(band, 0, 0);
  if (!state.frames) return;
  const x = ((state.frame + 0.5) / state.frames) * canvas.width;
  g.fillStyle = '#111';
  g.fillRect(Math.round(x) - 1, 0, 2 * (window.devicePixelRatio || 1), canvas.height);
}

function describe(s) {
  const pct = (100 * s.changes_nothing).toFixed(0);
  if (s.ignores_mode) return 'this model ignores the mode (the same path in every mode, everywhere)';
  return `median ${s.median_max_m.toFixed(3)} m apart · the mode changes nothing at ${pct} % `
    + `of moments (under ${s.threshold_m} m)`;
}

function setLabel(text, laneState) {
  label.textContent = text;
  canvas.dataset.laneState = laneState;
}

/** Show what state.sensitivity holds (sensitivity.js asks the server; the plot shares it). */
function render() {
  const model = counterfactualModel();
  const on = Boolean(state.counterfactual && state.run && model);
  canvas.hidden = !on;
  label.hidden = !on;
  if (!on) { laneFor = ''; return; }
  const s = state.sensitivity && state.sensitivity.run === state.run && state.sensitivity.model === model
    ? state.sensitivity : null;
  const key = s ? `${keyNow()}|${s.status}` : keyNow();
  if (key !== laneFor) {
    laneFor = key;
    lane = s && s.status === 'ready' ? s.data : null;
    band = null;
    delete canvas.dataset.ignoresMode;
    resize();
  }
  if (!s || s.status === 'computing') {
    const pct = s && s.progress ? ` ${(100 * s.progress).toFixed(0)} %` : '…';
    setLabel(`mode sensitivity of ${model}: computing${pct}`, 'computing');
  } else if (s.status === 'error') {
    setLabel(`mode sensitivity of ${model}: ${s.reason}`, 'error');
  } else {
    const data = s.data;
    canvas.dataset.frames = String(data.frames);
    canvas.dataset.ignoresMode = String(data.summary.ignores_mode);
    canvas.dataset.changesNothing = String(data.summary.changes_nothing);
    setLabel(`whole run: ${describe(data.summary)}`, 'ready');
    label.title = `mode sensitivity of ${model} over the run: ${describe(data.summary)}`;
  }
}

export function initSensitivityLane(timeline) {
  canvas = timeline.querySelector('[data-sensitivity-lane]');
  label = timeline.querySelector('[data-sensitivity-label]');
  canvas.addEventListener('pointerdown', (e) => {
    if (!state.frames) return;
    const rect = canvas.getBoundingClientRect();
    seek(Math.floor(((e.clientX - rect.left) / Math.max(rect.width, 1)) * state.frames));
  });
  new ResizeObserver(resize).observe(canvas);
  subscribe(['run', 'chosen', 'counterfactual', 'sensitivity'], render);
  subscribe('frame', invalidate);
  addPainter(paint);
}
