// Saliency over the moment's four frames: which pixels drove a model's 10th steer or motor value
// under a chosen behavioral mode. The server computes the maps (multinet/saliency.py, gradient x
// input) and sends them as 8-bit heat, one scale for the four images; the page only colours them
// in the palette's saliency colour, each pixel as opaque as its heat, times the opacity slider.
// One request at a time, the newest playhead wins; answers are kept per moment.

import { getSaliency } from './api.js';
import { showError } from './errors.js';
import { saliencyColor } from './modes.js';
import { invalidate } from './render.js';
import { state, subscribe } from './state.js';

const CACHE = 64;
const IMAGE_INDEX = { 'left-prev': 0, 'right-prev': 1, 'left-now': 2, 'right-now': 3 };

let root;
const choice = { on: false, model: '', mode: '', output: 'steer', opacity: 0.7 };
const maps = new Map(); // `${key}|${frame}` -> {frame, layers: [canvas x4], shares, value} or {error}
let inFlight = null;
let wanted = null;
let stamp = 0; // bumped whenever what the overlay shows changes: moment.js redraws then

/** The mode asked for: the chosen one, or the playhead moment's own (the page's labels). */
function modeAt(frame) {
  if (choice.mode) return choice.mode;
  const sig = state.signals;
  return sig ? sig.behavioral_names[sig.behavioral[frame]] : '';
}

const keyOf = (frame) => `${state.run}|${choice.model}|${modeAt(frame)}|${choice.output}|${frame}`;

/** A (H, W) uint8 heat map as an image in the saliency colour, alpha = heat. */
function layer(b64, width, height) {
  const bytes = Uint8Array.from(atob(b64), (c) => c.charCodeAt(0));
  const c = document.createElement('canvas');
  c.width = width;
  c.height = height;
  const g = c.getContext('2d');
  const img = g.createImageData(width, height);
  const hex = saliencyColor();
  const rgb = [1, 3, 5].map((i) => Number.parseInt(hex.slice(i, i + 2), 16));
  for (let i = 0; i < bytes.length; i += 1) {
    img.data[4 * i] = rgb[0];
    img.data[4 * i + 1] = rgb[1];
    img.data[4 * i + 2] = rgb[2];
    img.data[4 * i + 3] = bytes[i];
  }
  g.putImageData(img, 0, 0);
  return c;
}

function request(frame) {
  if (!choice.on || !choice.model || !state.run || frame < 0) return;
  const key = keyOf(frame);
  if (maps.has(key)) return;
  if (inFlight !== null) { wanted = frame; return; }
  inFlight = key;
  const status = root.querySelector('[data-saliency-status]');
  status.textContent = 'computing saliency…';
  getSaliency(state.run, frame, choice.model, { modes: [modeAt(frame)], outputs: [choice.output] })
    .then((body) => {
      const m = body.maps[0];
      maps.set(key, {
        frame,
        layers: m.pixels.map((p) => layer(p, body.width, body.height)),
        shares: m.shares,
        value: m.value,
        mode: m.mode,
        recorded: body.recorded_mode,
        seconds: body.seconds,
      });
      if (maps.size > CACHE) maps.delete(maps.keys().next().value);
    })
    .catch((err) => {
      maps.set(key, { frame, error: err.message });
      if (err.status !== 404) showError(err, 'computing the saliency maps');
    })
    .finally(() => {
      inFlight = null;
      stamp += 1;
      describe();
      invalidate();
      const next = wanted;
      wanted = null;
      if (next !== null && next !== frame) request(next);
      else if (state.frame !== frame) request(state.frame);
    });
}

function current() {
  return choice.on ? maps.get(keyOf(state.frame)) || null : null;
}

/** The status line: what is shown, and each image's share of the map. */
function describe() {
  const el = root.querySelector('[data-saliency-status]');
  const m = current();
  root.dataset.saliency = !choice.on ? 'off' : m && !m.error ? 'shown' : m ? 'error' : 'loading';
  if (!choice.on) { el.textContent = ''; return; }
  if (!m) { el.textContent = inFlight ? 'computing saliency…' : ''; return; }
  if (m.error) { el.textContent = m.error; el.title = m.error; return; }
  const pct = m.shares.map((s) => `${Math.round(s * 100)} %`);
  el.textContent = `${choice.output} ${m.value.toFixed(3)} under ${m.mode}${m.mode === m.recorded ? ' (recorded)' : ''}`
    + ` · share: left t−1 ${pct[0]}, right t−1 ${pct[1]}, left t ${pct[2]}, right t ${pct[3]}`;
  el.title = el.textContent; // the whole line, when the bar is too narrow for it
}

/** What moment.js adds to its redraw check: the overlay changed when this does. */
export const saliencyStamp = () => (choice.on ? `${stamp}|${choice.opacity}|${keyOf(state.frame)}` : 'off');

/** Draw view `id`'s map over its frame (moment.js calls it after the image). */
export function drawSaliency(g, id, w, h) {
  const m = current();
  if (!m || m.error) return;
  g.save();
  g.globalAlpha = choice.opacity;
  g.imageSmoothingEnabled = true;
  g.drawImage(m.layers[IMAGE_INDEX[id]], 0, 0, w, h);
  g.restore();
}

function fillModels() {
  const select = root.querySelector('select[data-saliency-model]');
  const names = state.chosen.length ? state.chosen : state.models.map((m) => m.name);
  select.replaceChildren(...names.map((n) => new Option(n, n)));
  if (!names.includes(choice.model)) choice.model = names[0] || '';
  select.value = choice.model;
  const info = state.models.find((m) => m.name === choice.model);
  const modes = root.querySelector('select[data-saliency-mode]');
  modes.replaceChildren(new Option('recorded mode', ''), ...((info && info.modes) || []).map((n) => new Option(n, n)));
  if (![...modes.options].some((o) => o.value === choice.mode)) choice.mode = '';
  modes.value = choice.mode;
}

function changed() {
  stamp += 1;
  describe();
  request(state.frame);
  invalidate();
}

export function initSaliency(el) {
  root = el;
  // the switch sits in the moment's heading; the controls take a row under the images only
  // while the overlay is on (the images then give up that row's height)
  const toggle = document.createElement('label');
  toggle.className = 'inline saliency-toggle';
  toggle.innerHTML = '<input type="checkbox" data-saliency-on> saliency';
  const head = root.closest('#moment').querySelector('.moment-head');
  head.insertBefore(toggle, head.querySelector('[data-legend]'));
  root.hidden = true;
  root.innerHTML = `
    <select data-saliency-model aria-label="saliency model"></select>
    <select data-saliency-mode aria-label="saliency mode"></select>
    <select data-saliency-output aria-label="saliency output">
      <option value="steer">10th steer</option><option value="motor">10th motor</option>
    </select>
    <label class="inline">opacity <input type="range" min="0" max="100" value="70" data-saliency-opacity aria-label="saliency opacity"></label>
    <span class="muted" data-saliency-status></span>`;
  const on = toggle.querySelector('[data-saliency-on]');
  on.addEventListener('change', () => {
    choice.on = on.checked;
    root.hidden = !on.checked;
    root.closest('#moment').dataset.saliencyOpen = String(on.checked);
    fillModels();
    changed();
  });
  root.querySelector('select[data-saliency-model]').addEventListener('change', (e) => { choice.model = e.target.value; fillModels(); changed(); });
  root.querySelector('select[data-saliency-mode]').addEventListener('change', (e) => { choice.mode = e.target.value; changed(); });
  root.querySelector('select[data-saliency-output]').addEventListener('change', (e) => { choice.output = e.target.value; changed(); });
  root.querySelector('[data-saliency-opacity]').addEventListener('input', (e) => {
    choice.opacity = Number(e.target.value) / 100;
    stamp += 1;
    invalidate();
  });
  subscribe(['models', 'chosen'], () => { fillModels(); if (choice.on) changed(); });
  subscribe('frame', () => { if (choice.on) { describe(); request(state.frame); } });
  subscribe('run', () => { maps.clear(); if (choice.on) changed(); });
  fillModels();
  describe();
}
