// Steer and motor around the playhead: ground truth against each compared model's prediction
// (its first step, drawn at the frame it predicts), and the full 10-step forecast of the moment at
// the playhead beside the ground truth at the same frames. Where a value belongs is the server's
// word: value k of moment t at frame t + offsets[k] (predictions.js keeps the offsets). A model
// whose prediction failed is named under the plots with the server's reason. Plain canvas,
// redrawn in the shared loop; colours from the one palette (modes.js).
// As in Foxglove's and Rerun's plots: a choosable window (2 s to the whole run), the wheel zooms,
// a drag pans away from the playhead (double-click comes back), and the pointer's frame is read
// out (time, ground truth and each model's value there) above the plots.
// Plots can be added above them: each model's error (the server's per moment), and the run's
// speed, the two models' disagreement and a model's mode sensitivity (plot-signals.js: the
// server's numbers, never recomputed here).

import { counterfactualModel } from './counterfactual.js';
import { groundTruthColor, markerColor, modeColor, modelColor } from './modes.js';
import { addToggles, renderSeries, setLayout, shownPanels } from './plot-controls.js';
import { PANELS, fitRange, parseLayout } from './plot-layout.js';
import {
  SIGNAL_PLOTS, disagreementSeries, sensitivitySeries, speedSeries, valueAt,
} from './plot-signals.js';
import { drawable, failedPredictions, forecastAt, valueForFrame } from './predictions.js';
import { showPredictionProgress } from './progress.js';
import { addPainter, invalidate } from './render.js';
import { state, subscribe, update } from './state.js';

const WINDOWS = [2, 4, 8, 16, 30]; // seconds offered; 0 is the whole run
const MIN_WINDOW_S = 0.5;
// what the plots show: `seconds` wide (0: the whole run), centred `pan` frames off the playhead
const view = { seconds: 8, pan: 0 };
let drag = null; // {x, pan} where a pan started
const PAD = { left: 34, right: 8, top: 16, bottom: 14 };
const SIGNALS = [
  { key: 'steer', kind: 'control', title: 'steer', low: 'left', high: 'right' },
  { key: 'motor', kind: 'control', title: 'motor', low: 'reverse', high: 'fast' },
  // the server's per-moment error (squared error of the 10th steer and motor), at its moment
  { key: 'error', kind: 'error', title: 'error', note: "each model's error at the moment (the server's), squared 0–1 units" },
  // one series each, as the server sent it (plot-signals.js)
  ...Object.entries(SIGNAL_PLOTS).map(([key, p]) => ({ key, kind: 'signal', title: p.title, unit: p.unit })),
];
const yZoom = new Map(); // plot key -> [lo, hi] chosen with Shift+wheel (double-click: back)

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

/** A y tick's text: few digits, and small numbers (errors, disagreements) as 1.2e-4. */
function tickText(v, lo, hi) {
  if (Math.max(Math.abs(lo), Math.abs(hi)) < 0.01 && v !== 0) return v.toExponential(1);
  const digits = hi - lo >= 0.5 ? 1 : Math.min(6, Math.ceil(-Math.log10(hi - lo)) + 1);
  return v.toFixed(digits);
}

/** The series of an added signal plot (speed, disagreement, sensitivity) from the server's. */
function signalOf(key) {
  if (key === 'speed') return speedSeries(state.signals);
  if (key === 'disagreement') {
    return disagreementSeries({
      scores: state.scores, run: state.run, chosen: state.chosen, predictions: state.predictions,
      labelsVersion: state.signals ? state.signals.labels_version : undefined,
    });
  }
  return sensitivitySeries(state.sensitivity, state.run, counterfactualModel());
}

const signalColor = (s) => (s.id === 'speed' ? groundTruthColor() : s.id === 'disagreement' ? markerColor('disagree') : modelColor(s.model));

function drawAxes(g, w, h, spec, x0, x1, yOf, [lo, hi], note) {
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
  for (const v of [lo, (lo + hi) / 2, hi]) {
    const y = Math.round(yOf(v)) + 0.5;
    g.beginPath();
    g.moveTo(PAD.left, y);
    g.lineTo(w - PAD.right, y);
    g.stroke();
    g.fillText(tickText(v, lo, hi), 2, y + 3);
  }
  g.fillStyle = '#1b1f24';
  g.font = '600 11px system-ui, sans-serif';
  const title = spec.unit ? `${spec.title} [${spec.unit}]` : spec.title; // the y unit, always said
  g.fillText(title, PAD.left, 11);
  const at = PAD.left + g.measureText(title).width + 8;
  g.font = '10px system-ui, sans-serif';
  g.fillStyle = '#8a929c';
  g.fillText(spec.kind === 'control' ? `0 ${spec.low} · 1 ${spec.high}` : note || spec.note, at, 11, Math.max(w - PAD.right - 48 - at, 40));
}

/** Words in the middle of a plot that has nothing to draw yet (computing) or at all. */
function drawNote(g, w, h, text) {
  g.fillStyle = '#5b636d';
  g.font = '11px system-ui, sans-serif';
  g.textAlign = 'center';
  g.fillText(text, PAD.left + (w - PAD.left - PAD.right) / 2, PAD.top + (h - PAD.top - PAD.bottom) / 2 + 4, w - PAD.left - PAD.right);
  g.textAlign = 'start';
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

/** The series a plot draws: [{id, color, width, dash, valueAt(i)}], hidden ones left out. */
function seriesOf(spec, ready, signal) {
  const hidden = new Set(state.plotLayout.hide);
  if (spec.kind === 'signal') {
    if (signal.state !== 'ready' || hidden.has(signal.id)) return [];
    return [{ id: signal.id, color: signalColor(signal), width: 1.4, dash: [], valueAt: (i) => valueAt(signal, i) }];
  }
  const out = [];
  for (const { name, pred } of ready) {
    if (spec.kind === 'error') {
      if (!hidden.has(name)) out.push({ id: name, color: modelColor(name), width: 1.4, dash: [], valueAt: (i) => (pred.error && Number.isFinite(pred.error[i]) ? pred.error[i] : null) });
      continue;
    }
    for (const step of state.plotLayout.steps) {
      const id = `${name}@${step}`;
      if (hidden.has(id) || (step === 1 && hidden.has(name))) continue;
      out.push({ id, color: modelColor(name), width: 1.2, dash: step === 1 ? [] : [4, 3], valueAt: (i) => valueForFrame(pred, spec.key, step - 1, i) });
    }
  }
  return out;
}

/** The plot's y range: a Shift+wheel choice, else the visible values (fit y; the added plots,
 * which have no natural scale, from 0 unless fit y), else 0-1 (steer and motor's whole range). */
function yRange(spec, series, truth, x0, x1) {
  if (yZoom.has(spec.key)) return yZoom.get(spec.key);
  const control = spec.kind === 'control';
  if (!state.plotLayout.fit && control) return [0, 1];
  const values = [];
  const a = Math.max(0, Math.floor(x0));
  const b = Math.min(state.frames - 1, Math.ceil(x1));
  for (let i = a; i <= b; i += 1) {
    if (truth && !state.plotLayout.hide.includes('truth')) values.push(truth[i]);
    for (const s of series) values.push(s.valueAt(i));
  }
  if (!control && !state.plotLayout.fit) values.push(0);
  return fitRange(values, spec.kind === 'error' ? [0, 1e-3] : [0, 1]);
}

function paintPlot({ canvas, spec }) {
  const sig = state.signals;
  if (!sig || !state.frames) return;
  const { g, w, h } = fit(canvas);
  const [x0, x1] = plotWindow();
  const scale = (w - PAD.left - PAD.right) / (x1 - x0);
  const ready = state.chosen
    .map((name) => ({ name, pred: state.predictions.get(name) }))
    .filter(({ pred }) => drawable(pred));
  const truth = spec.kind === 'control' ? sig[spec.key] : null;
  const signal = spec.kind === 'signal' ? signalOf(spec.key) : null;
  const series = seriesOf(spec, ready, signal);
  const range = yRange(spec, series, truth, x0, x1);
  const yOf = (v) => PAD.top + (1 - (v - range[0]) / (range[1] - range[0])) * (h - PAD.top - PAD.bottom);
  canvas.dataset.y = range.map((v) => v.toPrecision(4)).join(',');
  drawAxes(g, w, h, spec, x0, x1, yOf, range, signal && signal.note);
  if (signal) { // what the plot holds: ready, computing, none (no speed, one model), error
    canvas.dataset.state = signal.state;
    canvas.setAttribute('aria-label', `${spec.title}: ${signal.note}`);
    if (signal.state !== 'ready') drawNote(g, w, h, signal.note);
  }
  g.save();
  g.beginPath();
  g.rect(PAD.left, PAD.top - 2, w - PAD.left - PAD.right, h - PAD.top - PAD.bottom + 4);
  g.clip();
  const gt = groundTruthColor();
  let drawn = 0; // frames of the window where some model's value is drawn (data-drawn, tests)
  for (const s of series) {
    g.setLineDash(s.dash);
    line(g, x0, x0, x1, scale, yOf, s.color, s.width, (i) => {
      const v = s.valueAt(i);
      if (v !== null) drawn += 1;
      return v;
    });
  }
  g.setLineDash([]);
  canvas.dataset.drawn = String(drawn);
  canvas.dataset.series = String(series.length + (truth && !state.plotLayout.hide.includes('truth') ? 1 : 0));
  const f = state.frame;
  if (truth && !state.plotLayout.hide.includes('truth')) line(g, x0, x0, x1, scale, yOf, gt, 1.6, (i) => truth[i]);
  // the 10-step forecast of the moment at the playhead, on the frames it predicts
  let forecastFrames = null;
  for (const { name, pred } of truth ? ready : []) {
    const fc = forecastAt(pred, f);
    if (!fc || state.plotLayout.hide.includes(name) || state.plotLayout.hide.includes(`${name}@1`)) continue;
    forecastFrames = fc.frames;
    polyline(g, x0, scale, yOf, modelColor(name), 3, fc.frames.map((frame, k) => [frame, fc[spec.key][k]]));
  }
  if (forecastFrames && !state.plotLayout.hide.includes('truth')) {
    const at = forecastFrames.filter((i) => i < state.frames).map((i) => [i, truth[i]]);
    polyline(g, x0, scale, yOf, gt, 3, at);
  }
  g.restore();
  const px = PAD.left + (f - x0) * scale;
  g.fillStyle = 'rgba(17,17,17,0.8)';
  g.fillRect(Math.round(px) - 0.5, PAD.top - 2, 1, h - PAD.top - PAD.bottom + 4);
  const here = truth ? truth[f] : signal && valueAt(signal, f); // the value at the playhead
  if (here !== null && here !== undefined && Number.isFinite(here)) {
    g.fillStyle = truth ? gt : signalColor(signal); // in its series' colour
    g.font = '10px ui-monospace, monospace';
    g.fillText(truth ? here.toFixed(3) : here.toPrecision(3), w - PAD.right - 40, 11);
  }
  const hover = state.hover;
  if (hover !== null && hover >= x0 && hover <= x1) { // the crosshair every plot and the timeline share
    const hx = Math.round(PAD.left + (hover - x0) * scale) + 0.5;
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
  for (const spec of SIGNALS.filter((x) => shownPanels().includes(x.key))) {
    if (spec.kind === 'signal') {
      const s = signalOf(spec.key);
      const v = valueAt(s, frame);
      if (s.state === 'ready' && v !== null) parts.push(`${spec.title}: ${v.toPrecision(3)} ${spec.unit}`);
      continue;
    }
    if (spec.kind === 'error') {
      const errs = state.chosen.map((name) => [name, state.predictions.get(name)])
        .filter(([, p]) => drawable(p) && p.error && Number.isFinite(p.error[frame]))
        .map(([name, p]) => `${name} ${p.error[frame].toPrecision(3)}`);
      if (errs.length) parts.push(`error: ${errs.join(', ')}`);
      continue;
    }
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
  const hover = state.hover;
  if (hover === null || !state.signals) {
    box.textContent = '';
    delete box.dataset.frame;
    return;
  }
  box.textContent = readout(hover);
  box.title = box.textContent;
  box.dataset.frame = String(hover);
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

/** Shift+wheel: the y range zooms about the pointer's value (double-click: back to 0-1 / fit). */
function zoomY(canvas, e) {
  const [lo, hi] = (canvas.dataset.y || '0,1').split(',').map(Number);
  const rect = canvas.getBoundingClientRect();
  const t = 1 - (e.clientY - rect.top - PAD.top) / (rect.height - PAD.top - PAD.bottom);
  const at = lo + Math.max(0, Math.min(1, t)) * (hi - lo);
  const k = (e.deltaY || e.deltaX) > 0 ? 1.25 : 0.8; // Shift turns the wheel sideways in some browsers
  yZoom.set(canvas.dataset.plot, [at - (at - lo) * k, at + (hi - at) * k]);
  invalidate();
}

function initControls(root) {
  const head = root.querySelector('.plots-head');
  const fitBox = document.createElement('label');
  fitBox.className = 'inline';
  fitBox.title = 'y fits the values shown (Shift+wheel zooms y; double-click: back)';
  fitBox.innerHTML = '<input type="checkbox" data-plot-fit> fit y';
  const fitInput = fitBox.querySelector('input');
  fitInput.addEventListener('change', () => { yZoom.clear(); setLayout({ fit: fitInput.checked }); });
  const steps = document.createElement('select');
  steps.dataset.plotSteps = '';
  steps.setAttribute('aria-label', 'predicted steps drawn');
  steps.title = "which of each model's 10 predicted steps the plots draw";
  steps.addEventListener('change', () => {
    const k = Number(steps.value);
    if (!k) return;
    const have = state.plotLayout.steps;
    setLayout({ steps: have.includes(k) ? (have.length > 1 ? have.filter((s) => s !== k) : have) : [...have, k].sort((a, b) => a - b) });
  });
  const toggles = addToggles();
  const series = document.createElement('div');
  series.className = 'plot-series';
  series.dataset.plotSeries = '';
  const hint = head.querySelector('.hint');
  hint.before(fitBox, steps, ...toggles.map((t) => t.box), series);
  head.title = hint.textContent; // the gestures, said once on hover: the row keeps its height
  hint.remove();
  const sync = () => {
    const layout = state.plotLayout;
    fitInput.checked = layout.fit;
    toggles.forEach((t) => t.sync());
    steps.replaceChildren(new Option(`steps: ${layout.steps.join(', ')}`, ''),
      ...Array.from({ length: 10 }, (_, i) => new Option(`${layout.steps.includes(i + 1) ? '− ' : '+ '}step ${i + 1}`, String(i + 1))));
    steps.value = '';
    renderSeries(series);
    syncPanels(root);
    root.dataset.layout = JSON.stringify(layout);
    invalidate();
  };
  subscribe(['plotLayout', 'chosen', 'models', 'signals'], sync);
  sync();
}

/** The canvases of the shown plots, in PANELS' order: steer and motor always, the rest when
 * added (and, for speed, recorded). */
function syncPanels(root) {
  const want = shownPanels();
  let prev = null; // the canvas before this one (steer, first in PANELS, is the page's own)
  for (const key of PANELS) {
    let canvas = root.querySelector(`canvas[data-plot="${key}"]`);
    if (want.includes(key)) {
      if (!canvas) {
        canvas = document.createElement('canvas');
        canvas.dataset.plot = key;
        canvas.className = 'plot-extra';
        initPointer(canvas, root.querySelector('[data-plot-readout]'));
      }
      if (prev && prev.nextElementSibling !== canvas) prev.after(canvas);
      prev = canvas;
    } else if (canvas && canvas.classList.contains('plot-extra')) {
      canvas.remove();
    }
  }
  plots = SIGNALS.filter((spec) => want.includes(spec.key))
    .map((spec) => ({ canvas: root.querySelector(`canvas[data-plot="${spec.key}"]`), spec }));
}

function initPointer(canvas, box) {
  canvas.addEventListener('wheel', (e) => {
    if (!state.frames) return;
    e.preventDefault();
    if (e.shiftKey) { zoomY(canvas, e); return; }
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
    update({ hover: f >= 0 && f < state.frames ? f : null });
    showReadout(box);
    invalidate();
  });
  const stop = () => { drag = null; delete canvas.dataset.panning; };
  canvas.addEventListener('pointerup', stop);
  canvas.addEventListener('pointercancel', stop);
  canvas.addEventListener('pointerleave', () => { if (!drag) { update({ hover: null }); showReadout(box); invalidate(); } });
  canvas.addEventListener('dblclick', () => {
    view.pan = 0;
    plotsRoot.dataset.pan = '0';
    yZoom.delete(canvas.dataset.plot);
    invalidate();
  });
}

export function initPlots(root) {
  plotsRoot = root;
  initWindow(root);
  const box = root.querySelector('[data-plot-readout]');
  for (const key of ['steer', 'motor']) {
    const canvas = root.querySelector(`canvas[data-plot="${key}"]`);
    if (!canvas) throw new PlotError(`no canvas for the ${key} plot`);
    initPointer(canvas, box);
  }
  state.plotLayout = parseLayout(window.location.search);
  initControls(root);
  subscribe('run', () => { view.pan = 0; update({ hover: null }); showReadout(box); });
  subscribe('predictions', () => showReadout(box));
  addPainter(() => plots.forEach(paintPlot));
  subscribe(['frame', 'signals', 'predictions', 'chosen', 'hover', 'scores', 'sensitivity'], invalidate);
  const failed = root.querySelector('[data-plots-error]');
  subscribe(['predictions', 'chosen'], () => {
    const lines = failedPredictions().map(({ name, reason }) => `${name}: no predictions: ${reason}`);
    failed.textContent = lines.join('\n');
    failed.dataset.failed = String(lines.length);
  });
  showPredictionProgress(root.querySelector('[data-plots-progress]'));
  new ResizeObserver(invalidate).observe(root);
}
