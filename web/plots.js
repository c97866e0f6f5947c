// Steer and motor around the playhead: ground truth against each compared model's prediction
// (its first step, drawn at the frame it predicts), and the full 10-step forecast of the moment at
// the playhead beside the ground truth at the same frames. Where a value belongs is the server's
// word: value k of moment t at frame t + offsets[k] (predictions.js keeps the offsets). A model
// whose prediction failed is named under the plots with the server's reason. Plain canvas,
// redrawn in the shared loop; colours from the one palette (modes.js).
// As in Foxglove's and Rerun's plots: a choosable window (2 s to the whole run), the wheel zooms,
// a drag pans away from the playhead (double-click comes back), and the pointer's frame is read
// out (time, ground truth and each model's value there) above the plots.

import { groundTruthColor, modeColor, modelColor } from './modes.js';
import { drawable, failedPredictions, forecastAt, valueForFrame } from './predictions.js';
import { showPredictionProgress } from './progress.js';
import { addPainter, invalidate } from './render.js';
import { state, subscribe } from './state.js';

const WINDOWS = [2, 4, 8, 16, 30]; // seconds offered; 0 is the whole run
const MIN_WINDOW_S = 0.5;
// what the plots show: `seconds` wide (0: the whole run), centred `pan` frames off the playhead
const view = { seconds: 8, pan: 0 };
let hover = null; // {frame, plot} under the pointer
let drag = null; // {x, pan} where a pan started
const PAD = { left: 34, right: 8, top: 16, bottom: 14 };
const SIGNALS = [
  { key: 'steer', offset: 0, title: 'steer', low: 'left', high: 'right' },
  { key: 'motor', offset: 10, title: 'motor', low: 'reverse', high: 'fast' },
];

export class PlotError extends Error {
  constructor(message) {
    super(message);
    this.name = 'PlotError';
  }
}

let plots = [];

function fit(canvas) {
  const dpr = window.devicePixelRatio || 1;
  const w = canvas.clientWidth;
  const h = canvas.clientHeight;
  if (canvas.width !== Math.round(w * dpr) || canvas.height !== Math.round(h * dpr)) {
    canvas.width = Math.round(w * dpr);
    canvas.height = Math.round(h * dpr);
  }
  const g = canvas.getContext('2d');
  g.setTransform(dpr, 0, 0, dpr, 0, 0);
  return { g, w, h };
}

function drawAxes(g, w, h, spec, x0, x1, yOf) {
  g.clearRect(0, 0, w, h);
  g.fillStyle = '#fff';
  g.fillRect(0, 0, w, h);
  const sig = state.signals;
  // behavioral mode under the curve, faint, so a mode change is visible in the plot too
  const names = sig.behavioral_names;
  const left = Math.max(0, Math.floor(x0));
  const right = Math.min(state.frames, Math.ceil(x1));
  const scale = (w - PAD.left - PAD.right) / (x1 - x0);
  let start = left;
  for (let i = left + 1; i <= right; i += 1) {
    if (i === right || sig.behavioral[i] !== sig.behavioral[start]) {
      g.globalAlpha = 0.09;
      g.fillStyle = modeColor(names[sig.behavioral[start]]);
      g.fillRect(PAD.left + (start - x0) * scale, PAD.top, (i - start) * scale, h - PAD.top - PAD.bottom);
      g.globalAlpha = 1;
      start = i;
    }
  }
  g.strokeStyle = '#d5d9df';
  g.lineWidth = 1;
  g.fillStyle = '#5b636d';
  g.font = '10px system-ui, sans-serif';
  for (const v of [0, 0.5, 1]) {
    const y = Math.round(yOf(v)) + 0.5;
    g.beginPath();
    g.moveTo(PAD.left, y);
    g.lineTo(w - PAD.right, y);
    g.stroke();
    g.fillText(v.toFixed(1), 8, y + 3);
  }
  g.fillStyle = '#1b1f24';
  g.font = '600 11px system-ui, sans-serif';
  g.fillText(spec.title, PAD.left, 11);
  g.font = '10px system-ui, sans-serif';
  g.fillStyle = '#8a929c';
  g.fillText(`0 ${spec.low} · 1 ${spec.high}`, PAD.left + 40, 11);
}

/** A line over frames [from, to] of a plot whose left edge is frame `origin`. */
function line(g, origin, from, to, scale, yOf, color, width, valueAt) {
  g.strokeStyle = color;
  g.lineWidth = width;
  g.beginPath();
  let open = false;
  for (let i = Math.max(0, Math.floor(from)); i <= Math.min(state.frames - 1, Math.ceil(to)); i += 1) {
    const v = valueAt(i);
    if (v === null || Number.isNaN(v)) { open = false; continue; }
    const x = PAD.left + (i - origin) * scale;
    if (open) g.lineTo(x, yOf(v));
    else g.moveTo(x, yOf(v));
    open = true;
  }
  g.stroke();
}

/** A line through [frame, value] points (values of one forecast). */
function polyline(g, origin, scale, yOf, color, width, points) {
  g.strokeStyle = color;
  g.lineWidth = width;
  g.beginPath();
  points.forEach(([i, v], k) => {
    const x = PAD.left + (i - origin) * scale;
    if (k) g.lineTo(x, yOf(v));
    else g.moveTo(x, yOf(v));
  });
  g.stroke();
}

const rateOf = () => (state.detail && state.detail.frame_rate) || 30;

/** The frames [x0, x1] the plots show now. */
export function plotWindow() {
  if (!view.seconds) return [0, Math.max(state.frames - 1, 1)];
  const half = (view.seconds * rateOf()) / 2;
  const c = state.frame + view.pan;
  return [c - half, c + half];
}

function paintPlot({ canvas, spec }) {
  const sig = state.signals;
  if (!sig || !state.frames) return;
  const { g, w, h } = fit(canvas);
  const [x0, x1] = plotWindow();
  const scale = (w - PAD.left - PAD.right) / (x1 - x0);
  const yOf = (v) => PAD.top + (1 - v) * (h - PAD.top - PAD.bottom);
  drawAxes(g, w, h, spec, x0, x1, yOf);
  const truth = sig[spec.key];
  const gt = groundTruthColor();
  const ready = state.chosen
    .map((name) => ({ name, pred: state.predictions.get(name) }))
    .filter(({ pred }) => drawable(pred));
  let drawn = 0; // frames of the window where some model's value is drawn (data-drawn, tests)
  for (const { name, pred } of ready) {
    line(g, x0, x0, x1, scale, yOf, modelColor(name), 1.2, (i) => {
      const v = valueForFrame(pred, spec.key, 0, i);
      if (v !== null) drawn += 1;
      return v;
    });
  }
  canvas.dataset.drawn = String(drawn);
  line(g, x0, x0, x1, scale, yOf, gt, 1.6, (i) => truth[i]);
  // the 10-step forecast of the moment at the playhead, on the frames it predicts
  const f = state.frame;
  let forecastFrames = null;
  for (const { name, pred } of ready) {
    const fc = forecastAt(pred, f);
    if (!fc) continue;
    forecastFrames = fc.frames;
    polyline(g, x0, scale, yOf, modelColor(name), 3, fc.frames.map((frame, k) => [frame, fc[spec.key][k]]));
  }
  if (forecastFrames) {
    const at = forecastFrames.filter((i) => i < state.frames).map((i) => [i, truth[i]]);
    polyline(g, x0, scale, yOf, gt, 3, at);
  }
  const px = PAD.left + (f - x0) * scale;
  g.fillStyle = 'rgba(17,17,17,0.8)';
  g.fillRect(Math.round(px) - 0.5, PAD.top - 2, 1, h - PAD.top - PAD.bottom + 4);
  g.fillStyle = gt; // the ground truth's value at the playhead, in its colour
  g.font = '10px ui-monospace, monospace';
  g.fillText(truth[f].toFixed(3), w - PAD.right - 40, 11);
  if (hover && hover.frame >= x0 && hover.frame <= x1) {
    const hx = Math.round(PAD.left + (hover.frame - x0) * scale) + 0.5;
    g.strokeStyle = 'rgba(17,17,17,0.45)';
    g.setLineDash([3, 3]);
    g.beginPath();
    g.moveTo(hx, PAD.top);
    g.lineTo(hx, h - PAD.bottom);
    g.stroke();
    g.setLineDash([]);
  }
}

/** What the plots say at `frame`: time, and per signal the truth and each ready model's value. */
export function readout(frame) {
  const sig = state.signals;
  const parts = [`frame ${frame} · ${(frame / rateOf()).toFixed(2)} s`];
  for (const spec of SIGNALS) {
    const values = [`truth ${sig[spec.key][frame].toFixed(3)}`];
    for (const name of state.chosen) {
      const pred = state.predictions.get(name);
      if (!drawable(pred)) continue;
      const v = valueForFrame(pred, spec.key, 0, frame);
      values.push(`${name} ${v === null || Number.isNaN(v) ? '–' : v.toFixed(3)}`);
    }
    parts.push(`${spec.title}: ${values.join(', ')}`);
  }
  return parts.join(' · ');
}

function frameAtX(canvas, clientX) {
  const rect = canvas.getBoundingClientRect();
  const [x0, x1] = plotWindow();
  const scale = (rect.width - PAD.left - PAD.right) / (x1 - x0);
  return { frame: x0 + (clientX - rect.left - PAD.left) / scale, scale };
}

function showReadout(box) {
  if (!hover || !state.signals) {
    box.textContent = '';
    delete box.dataset.frame;
    return;
  }
  box.textContent = readout(hover.frame);
  box.title = box.textContent;
  box.dataset.frame = String(hover.frame);
}

/** Choose the window: one of WINDOWS seconds, 0 for the whole run, or a zoomed width. */
export function setWindow(seconds) {
  const total = state.frames / rateOf();
  view.seconds = seconds && total ? Math.max(MIN_WINDOW_S, Math.min(seconds, total)) : 0;
  if (!view.seconds) view.pan = 0;
  windowSelect.value = String(view.seconds);
  if (windowSelect.value !== String(view.seconds)) {
    const zoomed = windowSelect.querySelector('option[data-zoomed]') || windowSelect.appendChild(new Option('', ''));
    zoomed.dataset.zoomed = 'true';
    zoomed.value = String(view.seconds);
    zoomed.textContent = `${view.seconds.toFixed(1)} s`;
    windowSelect.value = zoomed.value;
  }
  plotsRoot.dataset.window = String(view.seconds);
  invalidate();
}

let windowSelect;
let plotsRoot;

function initWindow(root) {
  windowSelect = root.querySelector('select[data-plot-window]');
  windowSelect.replaceChildren(...WINDOWS.map((s) => new Option(`${s} s`, String(s))), new Option('whole run', '0'));
  windowSelect.value = String(view.seconds);
  windowSelect.addEventListener('change', () => setWindow(Number(windowSelect.value)));
}

function initPointer(canvas, box) {
  canvas.addEventListener('wheel', (e) => {
    if (!state.frames) return;
    e.preventDefault();
    const now = view.seconds || state.frames / rateOf();
    setWindow(now * (e.deltaY > 0 ? 1.25 : 0.8));
  }, { passive: false });
  canvas.addEventListener('pointerdown', (e) => {
    if (e.button !== 0 || !view.seconds) return;
    drag = { x: e.clientX, pan: view.pan };
    try { canvas.setPointerCapture(e.pointerId); } catch { /* a synthetic pointer */ }
    canvas.dataset.panning = 'true';
  });
  canvas.addEventListener('pointermove', (e) => {
    const { frame, scale } = frameAtX(canvas, e.clientX);
    if (drag) {
      view.pan = drag.pan - (e.clientX - drag.x) / scale;
      plotsRoot.dataset.pan = String(Math.round(view.pan));
    }
    const f = Math.round(frame);
    hover = f >= 0 && f < state.frames ? { frame: f } : null;
    showReadout(box);
    invalidate();
  });
  const stop = () => { drag = null; delete canvas.dataset.panning; };
  canvas.addEventListener('pointerup', stop);
  canvas.addEventListener('pointercancel', stop);
  canvas.addEventListener('pointerleave', () => { if (!drag) { hover = null; showReadout(box); invalidate(); } });
  canvas.addEventListener('dblclick', () => { view.pan = 0; plotsRoot.dataset.pan = '0'; invalidate(); });
}

export function initPlots(root) {
  plotsRoot = root;
  initWindow(root);
  const box = root.querySelector('[data-plot-readout]');
  plots = SIGNALS.map((spec) => {
    const canvas = root.querySelector(`canvas[data-plot="${spec.key}"]`);
    if (!canvas) throw new PlotError(`no canvas for the ${spec.key} plot`);
    initPointer(canvas, box);
    return { canvas, spec };
  });
  subscribe('run', () => { view.pan = 0; hover = null; showReadout(box); });
  subscribe('predictions', () => showReadout(box));
  addPainter(() => plots.forEach(paintPlot));
  subscribe(['frame', 'signals', 'predictions', 'chosen'], invalidate);
  const failed = root.querySelector('[data-plots-error]');
  subscribe(['predictions', 'chosen'], () => {
    const lines = failedPredictions().map(({ name, reason }) => `${name}: no predictions: ${reason}`);
    failed.textContent = lines.join('\n');
    failed.dataset.failed = String(lines.length);
  });
  showPredictionProgress(root.querySelector('[data-plots-progress]'));
  new ResizeObserver(invalidate).observe(root);
}
