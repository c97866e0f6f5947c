// The moment view: the four images of a data moment (left and right camera, t-1 and t), with the
// ground-truth and predicted 10-step trajectories drawn on the left camera image at t.
// Images come from the FrameCache (nearest loaded frame while the exact one loads); paths come
// from /trajectories, one request at a time, latest playhead wins, cached per frame. The label says
// which frames the moment's forecast belongs to (the server's offsets, kept by predictions.js);
// colours are the one palette's (modes.js).

import { getTrajectories } from './api.js';
import { showError } from './errors.js';
import { FrameCache } from './frames.js';
import { groundTruthColor, modelColor } from './modes.js';
import { drawable, forecastAt } from './predictions.js';
import { addPainter, invalidate } from './render.js';
import { drawSaliency, initSaliency, saliencyStamp } from './saliency.js';
import { state, subscribe } from './state.js';

const VIEWS = [
  { id: 'left-prev', camera: 'left', dt: -1, label: 'left, t−1' },
  { id: 'right-prev', camera: 'right', dt: -1, label: 'right, t−1' },
  { id: 'left-now', camera: 'left', dt: 0, label: 'left, t' },
  { id: 'right-now', camera: 'right', dt: 0, label: 'right, t' },
];
const PATH_CACHE = 3000;
// The longest path of a moment is drawn at least this long (pixels inside the 168x94 image; at
// the sample runs' cruising speed a path is 30-40):
// on a slow moment the server stretches every path's pixels by one `scale` and the page says so.
export const MIN_PATH_PX = 24;

export class MomentError extends Error {
  constructor(message) {
    super(message);
    this.name = 'MomentError';
  }
}

let canvases = {};
let root;
let frameErrors = 0;
export const frames = new FrameCache({
  onLoad: (index) => { if (Math.abs(index - state.frame) <= 2) invalidate(); },
  onError: (err) => { frameErrors += 1; if (frameErrors <= 3) showError(err, 'loading a camera frame'); },
});

// trajectories: key `${frame}` -> response; one request in flight, the newest wanted next
const paths = new Map();
let pathsFor = '';
let pathInFlight = null;
let pathWanted = null;

/** The models whose paths are asked for: a model whose prediction failed is named once, elsewhere. */
function pathModels() {
  return state.chosen.filter((name) => {
    const p = state.predictions.get(name);
    return !(p && p.status === 'error');
  });
}

function pathKey() {
  return `${state.run}|${pathModels().join(',')}`;
}

function requestPaths(frame) {
  if (!state.run) return;
  if (pathKey() !== pathsFor) { paths.clear(); pathsFor = pathKey(); }
  if (paths.has(frame)) return;
  if (pathInFlight !== null) { pathWanted = frame; return; }
  pathInFlight = frame;
  const key = pathsFor;
  // frame 0 has no t-1 images, so no moment to predict from: ground truth only
  getTrajectories(state.run, frame, frame === 0 ? [] : pathModels(), MIN_PATH_PX)
    .then((data) => {
      if (key !== pathsFor) return;
      paths.set(frame, data);
      if (paths.size > PATH_CACHE) paths.delete(paths.keys().next().value);
      if (Math.abs(frame - state.frame) <= 3) invalidate();
    })
    .catch((err) => {
      if (key !== pathsFor) return;
      paths.set(frame, { error: err.message });
      if (frame === state.frame) root.querySelector('[data-paths-error]').textContent = err.message;
      // 404: no such frame; 422: a model cannot predict this run, which Compare and the plots
      // name once (and the paths are asked again without it): not a toast per frame
      if (err.status !== 404 && err.status !== 422) showError(err, 'loading the trajectories');
    })
    .finally(() => {
      pathInFlight = null;
      const next = pathWanted;
      pathWanted = null;
      if (next !== null && next !== frame) requestPaths(next);
      else if (state.frame !== frame) requestPaths(state.frame);
    });
}

function nearestPaths(frame) {
  for (let d = 0; d <= 3; d += 1) {
    for (const f of d ? [frame - d, frame + d] : [frame]) {
      const p = paths.get(f);
      if (p && !p.error) return p;
    }
  }
  return null;
}

/** One path of pixels [u, v] (null: behind the camera) in image pixels scaled by sx, sy. */
export function drawPath(g, pixels, sx, sy, color, width) {
  g.strokeStyle = color;
  g.lineWidth = width;
  g.beginPath();
  let open = false;
  for (const p of pixels) {
    if (!p) { open = false; continue; }
    const [u, v] = p;
    if (open) g.lineTo(u * sx, v * sy);
    else g.moveTo(u * sx, v * sy);
    open = true;
  }
  g.stroke();
  g.fillStyle = color;
  for (const p of pixels) {
    if (p) g.fillRect(p[0] * sx - 1.5, p[1] * sy - 1.5, 3, 3);
  }
}

function drawTrajectories(g, w, h) {
  const data = shown.get('left-now').overlay;
  if (!data || !state.detail) return false;
  const sx = w / state.detail.width;
  const sy = h / state.detail.height;
  g.save();
  g.lineJoin = 'round';
  g.lineCap = 'round';
  if (data.ground_truth) {
    drawPath(g, data.ground_truth.pixels, sx, sy, 'rgba(255,255,255,0.85)', 5);
    drawPath(g, data.ground_truth.pixels, sx, sy, groundTruthColor(), 2.5);
  }
  for (const [name, path] of Object.entries(data.models || {})) {
    drawPath(g, path.pixels, sx, sy, modelColor(name), 2.5);
  }
  g.restore();
  const all = [data.ground_truth, ...Object.values(data.models || {})].filter(Boolean);
  const inImage = (p) => pixelLength(p.pixels, state.detail.width, state.detail.height);
  root.dataset.pathPx = String(Math.round(Math.max(0, ...all.map(inImage))));
  sayScale(data.scale || 1);
  return true;
}

/** A strip's length on a w x h image (the segments whose two ends are visible and inside). */
export function pixelLength(pixels, w, h) {
  const inside = (p) => p && p[0] >= 0 && p[0] <= w && p[1] >= 0 && p[1] <= h;
  let total = 0;
  for (let i = 1; i < pixels.length; i += 1) {
    const a = pixels[i - 1];
    const b = pixels[i];
    if (inside(a) && inside(b)) total += Math.hypot(b[0] - a[0], b[1] - a[1]);
  }
  return total;
}

/** The note beside the legend when the server stretched the paths to read on a slow moment. */
function sayScale(scale) {
  root.dataset.pathsScale = String(scale);
  const note = root.querySelector('[data-paths-scale-note]');
  if (!note) return;
  note.hidden = scale <= 1;
  note.textContent = scale > 1 ? `paths drawn ×${scale} long (a slow moment)` : '';
  note.title = 'the car moves slowly here: its 10 steps cover little ground, so every path is '
    + 'stretched by the same factor to read (the shape and the other paths keep their proportion)';
}

const shown = new Map(); // view id -> what its canvas shows now (skip redrawing the same)
const imaged = new Map(); // view id -> {run, size} of the camera image its canvas last got
let extraOverlay = null; // {current(frame) -> data | null, draw(g, data, sx, sy)}: counterfactual.js

/** Another layer on the left camera image at t (one at a time): drawn after the paths. */
export function setOverlay(overlay) {
  extraOverlay = overlay;
  shown.clear();
  invalidate();
}

function paint() {
  if (!state.run || !state.frames) return;
  let exact = true;
  for (const view of VIEWS) {
    const c = canvases[view.id];
    const index = Math.max(0, state.frame + view.dt);
    const hit = frames.nearest(index, view.camera);
    if (!hit || hit.index !== index) exact = false;
    const overlay = view.id === 'left-now' ? nearestPaths(state.frame) : null;
    const extra = view.id === 'left-now' && extraOverlay ? extraOverlay.current(state.frame) : null;
    const what = hit ? hit.bitmap : null;
    const last = shown.get(view.id);
    const sal = saliencyStamp();
    if (last && last.what === what && last.overlay === overlay && last.extra === extra
        && last.size === c.width && last.sal === sal) continue;
    const g = c.getContext('2d');
    if (!hit) {
      // never blank once this run showed an image here: the last one stays until the next
      // decodes (data-exact says it is not the playhead's frame)
      const kept = imaged.get(view.id);
      if (kept && kept.run === state.run && kept.size === c.width) continue;
      shown.set(view.id, { what, overlay, extra, size: c.width, sal });
      g.fillStyle = '#2a2f36';
      g.fillRect(0, 0, c.width, c.height);
      continue;
    }
    shown.set(view.id, { what, overlay, extra, size: c.width, sal });
    imaged.set(view.id, { run: state.run, size: c.width });
    g.drawImage(hit.bitmap, 0, 0, c.width, c.height);
    drawSaliency(g, view.id, c.width, c.height);
    if (view.id === 'left-now') {
      const drawn = drawTrajectories(g, c.width, c.height);
      root.dataset.paths = drawn ? 'drawn' : 'none';
      if (extra && state.detail) {
        extraOverlay.draw(g, extra, c.width / state.detail.width, c.height / state.detail.height);
      }
    }
  }
  root.dataset.shownFrame = String(state.frame);
  root.dataset.exact = String(exact);
  root.querySelector('[data-moment-label]').textContent = momentLabel();
}

function momentLabel() {
  const sig = state.signals;
  if (!sig) return '';
  const i = state.frame;
  const t = sig.timestamps[i] - sig.timestamps[0];
  const mode = sig.behavioral_names[sig.behavioral[i]];
  const op = sig.operation_names[sig.operation[i]];
  return `frame ${i} / ${state.frames - 1} · ${t.toFixed(2)} s · ${mode} · ${op}${forecastLabel(i)}`;
}

/** Which frames the moment's 10 predicted values belong to, as the server aligned them. */
function forecastLabel(frame) {
  for (const name of state.chosen) {
    const p = state.predictions.get(name);
    const fc = drawable(p) ? forecastAt(p, frame) : null;
    if (fc) return ` · predicts ${fc.frames[0]}–${fc.frames[fc.frames.length - 1]}`;
  }
  return '';
}

function buildLegend() {
  const legend = root.querySelector('[data-legend]');
  legend.replaceChildren();
  const item = (color, text) => {
    const span = document.createElement('span');
    span.className = 'legend-item';
    const sw = document.createElement('i');
    sw.style.background = color;
    span.append(sw, text);
    legend.append(span);
  };
  item(groundTruthColor(), 'ground truth');
  for (const name of state.chosen) item(modelColor(name), name);
  const note = document.createElement('span');
  note.className = 'paths-scale-note';
  note.dataset.pathsScaleNote = '';
  note.hidden = true;
  legend.append(note);
  sayScale(Number(root.dataset.pathsScale || 1));
}

export function initMoment(el) {
  root = el;
  // the heading wraps when the card is narrow (label, toggles, legend): the images take what it leaves
  const head = root.querySelector('.moment-head');
  new ResizeObserver(() => root.style.setProperty('--head-h', `${head.offsetHeight}px`)).observe(head);
  const bar = root.querySelector('[data-saliency]'); // it wraps at 1280: the images leave its height
  new ResizeObserver(() => root.style.setProperty('--saliency-h', `${bar.offsetHeight}px`)).observe(bar);
  const grid = root.querySelector('[data-images]');
  for (const view of VIEWS) {
    const figure = document.createElement('figure');
    const c = document.createElement('canvas');
    c.width = 336;
    c.height = 188;
    c.dataset.view = view.id;
    const cap = document.createElement('figcaption');
    cap.textContent = view.label;
    figure.append(c, cap);
    grid.append(figure);
    canvases[view.id] = c;
  }
  subscribe('frame', (frame) => {
    frames.focus(frame);
    requestPaths(frame);
    root.querySelector('[data-paths-error]').textContent = '';
    invalidate();
  });
  subscribe('chosen', () => { buildLegend(); shown.clear(); requestPaths(state.frame); invalidate(); });
  subscribe('models', buildLegend); // each model's colour arrives with /models
  subscribe('predictions', () => {
    if (pathKey() === pathsFor) return;
    root.querySelector('[data-paths-error]').textContent = '';
    shown.clear();
    requestPaths(state.frame);
  });
  subscribe('detail', (detail) => {
    if (!detail) return;
    for (const c of Object.values(canvases)) {
      c.width = detail.width * 2;
      c.height = detail.height * 2;
    }
  });
  addPainter(paint);
  buildLegend();
  initSaliency(root.querySelector('[data-saliency]'));
}

/** Whether every image of the moment at `frame` is loaded (playback prefers such frames). */
export function momentLoaded(frame) {
  return VIEWS.every((v) => frames.has(Math.max(0, frame + v.dt), v.camera));
}

/** A new run is open: forget its predecessor's frames and paths. */
export function openMoment(run, count) {
  shown.clear();
  imaged.clear();
  frames.open(run, count);
  paths.clear();
  pathsFor = pathKey();
  frameErrors = 0;
  frames.focus(state.frame);
  requestPaths(state.frame);
}

/** Forget cached paths (predictions changed, e.g. labels edited). */
export function forgetPaths() {
  paths.clear();
  shown.clear();
  requestPaths(state.frame);
}
