// The timeline: the whole run at once. Operation modes on top (corrections in red), behavioral
// mode bands below, a strip for picking a range to label, the playhead across all of them.
// Dragging on the bands scrubs; dragging on the range strip (or with Shift anywhere) selects.
// The bands are drawn once into an offscreen canvas; each animation frame only copies them and
// draws the playhead and selection, which keeps scrubbing at display rate.

import { addPainter, framesDrawn, invalidate } from './render.js';
import { modeNames, seek, state, subscribe, update } from './state.js';
import { modeColor, operationColor, toSegments } from './modes.js';
import { drawExclusions } from './exclusions.js';
import { initSensitivityLane } from './sensitivity-lane.js';

const ROWS = { operation: [4, 14], behavioral: [20, 30], range: [54, 14], ticks: [70, 14] };
const HEIGHT = 86;

export class TimelineError extends Error {
  constructor(message) {
    super(message);
    this.name = 'TimelineError';
  }
}

let canvas;
let ctx;
let bands = null; // offscreen canvas with the static rows
let cssWidth = 0;
let drag = null; // {kind: 'scrub'|'select', anchor, t0, f0, frames:Set}

const xOf = (frame) => (state.frames ? (frame / state.frames) * cssWidth : 0);
const frameAt = (x) => Math.floor((x / Math.max(cssWidth, 1)) * state.frames);

function resize() {
  const dpr = window.devicePixelRatio || 1;
  cssWidth = canvas.clientWidth;
  canvas.width = Math.round(cssWidth * dpr);
  canvas.height = Math.round(HEIGHT * dpr);
  ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
  bands = null;
  invalidate();
}

function drawBands() {
  const dpr = window.devicePixelRatio || 1;
  const off = document.createElement('canvas');
  off.width = canvas.width;
  off.height = canvas.height;
  const g = off.getContext('2d');
  g.setTransform(dpr, 0, 0, dpr, 0, 0);
  const sig = state.signals;
  if (!sig || !state.frames) return off;
  const span = (seg, [y, h], color) => {
    const x0 = xOf(seg.start);
    g.fillStyle = color;
    g.fillRect(x0, y, Math.max(xOf(seg.stop) - x0, 1), h);
  };
  const ops = sig.operation_names;
  for (const seg of toSegments(sig.operation)) span(seg, ROWS.operation, operationColor(ops[seg.value]));
  const names = modeNames();
  for (const seg of toSegments(sig.behavioral)) span(seg, ROWS.behavioral, modeColor(names[seg.value]));
  const [top] = ROWS.operation;
  canvas.dataset.exclusions = drawExclusions(g, xOf, [top, ROWS.behavioral[0] + ROWS.behavioral[1] - top]).join(' ');
  g.fillStyle = '#eef0f3';
  g.fillRect(0, ROWS.range[0], cssWidth, ROWS.range[1]);
  g.fillStyle = '#8a929c';
  g.font = '10px system-ui, sans-serif';
  g.fillText('drag here (or Shift+drag) to select frames to label', 6, ROWS.range[0] + 10);
  drawTicks(g);
  return off;
}

function drawTicks(g) {
  const rate = (state.detail && state.detail.frame_rate) || 30;
  const seconds = state.frames / rate;
  const step = [1, 2, 5, 10, 15, 30, 60, 120, 300].find((s) => (cssWidth / seconds) * s > 60) || 600;
  g.fillStyle = '#5b636d';
  g.strokeStyle = '#b7bec7';
  g.font = '10px system-ui, sans-serif';
  const [y] = ROWS.ticks;
  for (let s = 0; s <= seconds; s += step) {
    const x = xOf(s * rate);
    g.beginPath();
    g.moveTo(x + 0.5, y);
    g.lineTo(x + 0.5, y + 4);
    g.stroke();
    g.fillText(`${s}s`, Math.min(x + 2, cssWidth - 24), y + 12);
  }
}

function paint() {
  if (!ctx) return;
  if (!bands) bands = drawBands();
  ctx.clearRect(0, 0, cssWidth, HEIGHT);
  ctx.drawImage(bands, 0, 0, cssWidth, HEIGHT);
  if (!state.frames) return;
  const sel = state.selection;
  if (sel) {
    const x0 = xOf(sel.start);
    const w = Math.max(xOf(sel.stop) - x0, 2);
    ctx.fillStyle = 'rgba(20, 24, 32, 0.18)';
    ctx.fillRect(x0, 0, w, ROWS.range[0] + ROWS.range[1]);
    ctx.fillStyle = '#1b1f24';
    ctx.fillRect(x0, ROWS.range[0], w, ROWS.range[1]);
  }
  const x = xOf(state.frame + 0.5);
  ctx.fillStyle = '#111';
  ctx.fillRect(Math.round(x) - 1, 0, 2, ROWS.ticks[0]);
  ctx.beginPath();
  ctx.moveTo(x - 5, 0);
  ctx.lineTo(x + 5, 0);
  ctx.lineTo(x, 6);
  ctx.fill();
  if (state.hover !== null) { // the plots' crosshair, shared
    const hx = Math.round(xOf(state.hover + 0.5)) + 0.5;
    ctx.strokeStyle = 'rgba(17,17,17,0.55)';
    ctx.setLineDash([3, 3]);
    ctx.beginPath();
    ctx.moveTo(hx, 0);
    ctx.lineTo(hx, ROWS.ticks[0]);
    ctx.stroke();
    ctx.setLineDash([]);
  }
  canvas.dataset.hover = state.hover === null ? '' : String(state.hover);
  canvas.dataset.frame = String(state.frame);
  if (drag) drag.frames.add(state.frame);
}

function pointerDown(e) {
  if (!state.frames || e.button !== 0) return;
  const rect = canvas.getBoundingClientRect();
  const y = e.clientY - rect.top;
  const frame = frameAt(e.clientX - rect.left);
  const select = e.shiftKey || y >= ROWS.range[0] - 2;
  try { canvas.setPointerCapture(e.pointerId); } catch { /* a synthetic pointer: nothing to capture */ }
  drag = { kind: select ? 'select' : 'scrub', anchor: frame, t0: performance.now(), f0: framesDrawn(), frames: new Set() };
  canvas.dataset.dragging = drag.kind;
  if (select) setSelection(frame, frame + 1);
  else seek(frame);
  e.preventDefault();
}

function pointerMove(e) {
  if (!drag) return;
  const rect = canvas.getBoundingClientRect();
  const frame = Math.max(0, Math.min(state.frames - 1, frameAt(e.clientX - rect.left)));
  if (drag.kind === 'select') setSelection(Math.min(drag.anchor, frame), Math.max(drag.anchor, frame) + 1);
  else seek(frame);
}

function pointerUp() {
  if (!drag) return;
  const seconds = (performance.now() - drag.t0) / 1000;
  if (drag.kind === 'scrub' && seconds > 0.25) {
    // frames the page drew per second while scrubbing, and distinct moments it showed
    canvas.dataset.dragFps = ((framesDrawn() - drag.f0) / seconds).toFixed(1);
    canvas.dataset.dragMoments = String(drag.frames.size);
  }
  drag = null;
  delete canvas.dataset.dragging;
}

export function setSelection(start, stop) {
  const s = Math.max(0, Math.min(start, state.frames));
  const t = Math.max(s, Math.min(stop, state.frames));
  update({ selection: t > s ? { start: s, stop: t } : null });
}

export function initTimeline(root) {
  canvas = root.querySelector('canvas');
  if (!canvas) throw new TimelineError('the timeline needs a <canvas> inside #timeline');
  ctx = canvas.getContext('2d');
  canvas.addEventListener('pointerdown', pointerDown);
  canvas.addEventListener('pointermove', pointerMove);
  canvas.addEventListener('pointerup', pointerUp);
  canvas.addEventListener('pointercancel', pointerUp);
  new ResizeObserver(resize).observe(canvas);
  subscribe(['signals', 'detail', 'labels'], () => { bands = null; invalidate(); });
  subscribe(['frame', 'selection', 'hover'], invalidate);
  addPainter(paint);
  resize();
  initSensitivityLane(root); // the mode-sensitivity lane under the bands (every-mode toggle)
}

/** The behavioral bands changed (a label edit): redraw them. */
export function redrawBands() {
  bands = null;
  invalidate();
}
