// Comparing models on the open run: pick models, see the paper's validation loss (MSE of the
// 10th steer and 10th motor value) per behavioral mode, and jump to the moments where a model
// errs most and where MultiNet and MTL disagree most.

import { listModels } from './api.js';
import { showError } from './errors.js';
import { modeColor, modelColor } from './modes.js';
import { OUTPUTS, predictionAt } from './predictions.js';
import { modeNames, seek, state, subscribe, update } from './state.js';

const MAX_MODELS = 8;
const TOP = 10; // moments kept per ranking
const APART = 15; // frames between two listed moments, so the list is not one bad second

export class CompareError extends Error {
  constructor(message) {
    super(message);
    this.name = 'CompareError';
  }
}

let root;
let rankings = { worst: [], disagree: [] };
const cursor = { worst: -1, disagree: -1 };

/** Per-mode validation losses of one model on this run: {mode: {loss, steer, motor, n}}. */
export function modeLosses(pred) {
  const sig = state.signals;
  const names = modeNames();
  const acc = {};
  for (const name of [...names, 'all']) acc[name] = { steer: 0, motor: 0, n: 0 };
  const n = state.frames;
  for (let t = 0; t + 9 < n; t += 1) {
    const p = predictionAt(pred, t);
    if (!p) continue;
    const ds = p.steer[9] - sig.steer[t + 9];
    const dm = p.motor[9] - sig.motor[t + 9];
    for (const key of [names[sig.behavioral[t]], 'all']) {
      const a = acc[key];
      a.steer += ds * ds;
      a.motor += dm * dm;
      a.n += 1;
    }
  }
  for (const a of Object.values(acc)) {
    a.steer = a.n ? a.steer / a.n : NaN;
    a.motor = a.n ? a.motor / a.n : NaN;
    a.loss = (a.steer + a.motor) / 2;
  }
  return acc;
}

/** The `TOP` frames with the largest score, at least APART frames from each other. */
function topFrames(score) {
  const order = Array.from(score.keys()).filter((i) => Number.isFinite(score[i])).sort((a, b) => score[b] - score[a]);
  const out = [];
  for (const i of order) {
    if (out.every((j) => Math.abs(i - j) >= APART)) out.push(i);
    if (out.length >= TOP) break;
  }
  return out;
}

function errorScores(pred) {
  const sig = state.signals;
  const score = new Float64Array(state.frames).fill(NaN);
  for (let t = 0; t + 9 < state.frames; t += 1) {
    const p = predictionAt(pred, t);
    if (!p) continue;
    score[t] = ((p.steer[9] - sig.steer[t + 9]) ** 2 + (p.motor[9] - sig.motor[t + 9]) ** 2) / 2;
  }
  return score;
}

function disagreementScores(a, b) {
  const score = new Float64Array(state.frames).fill(NaN);
  for (let t = 0; t < state.frames; t += 1) {
    if (!a.valid[t] || !b.valid[t]) continue;
    let s = 0;
    for (let k = 0; k < OUTPUTS; k += 1) s += (a.values[t * OUTPUTS + k] - b.values[t * OUTPUTS + k]) ** 2;
    score[t] = s / OUTPUTS;
  }
  return score;
}

const fmt = (v) => (Number.isFinite(v) ? v.toFixed(4) : '–');

function readyModels() {
  return state.chosen
    .map((name) => ({ name, pred: state.predictions.get(name), info: state.models.find((m) => m.name === name) }))
    .filter((m) => m.pred && m.pred.status === 'ready');
}

function renderTable() {
  const table = root.querySelector('[data-error-table]');
  const ready = readyModels();
  const pending = state.chosen.filter((n) => !ready.some((m) => m.name === n));
  const status = root.querySelector('[data-compare-status]');
  status.replaceChildren();
  for (const name of pending) {
    const p = state.predictions.get(name);
    const div = document.createElement('div');
    div.className = 'pending';
    if (p && p.status === 'error') {
      div.textContent = `${name}: ${p.error}`;
      div.classList.add('error-text');
    } else {
      div.innerHTML = '<span class="spinner" aria-hidden="true"></span>';
      div.append(`${name}: computing predictions ${Math.round(100 * ((p && p.progress) || 0))}%`);
      div.dataset.computing = name;
    }
    status.append(div);
  }
  if (!state.signals || !ready.length) {
    table.replaceChildren();
    table.dataset.rows = '0';
    return;
  }
  const names = [...modeNames(), 'all'];
  const losses = ready.map((m) => ({ ...m, losses: modeLosses(m.pred) }));
  const head = document.createElement('tr');
  head.append(th('mode'), ...losses.map((m) => th(m.name, modelColor(state.chosen, m.name))));
  const mn = losses.find((m) => m.info && m.info.kind === 'multinet');
  const mtl = losses.find((m) => m.info && m.info.kind === 'mtl');
  if (mn && mtl) head.append(th('ΔLoss %'));
  const rows = names.map((mode) => {
    const tr = document.createElement('tr');
    tr.dataset.mode = mode;
    const label = th(mode, mode === 'all' ? '' : modeColor(mode));
    label.title = `${losses[0].losses[mode].n} moments`;
    tr.append(label);
    for (const m of losses) {
      const td = document.createElement('td');
      const l = m.losses[mode];
      td.textContent = fmt(l.loss);
      td.title = `steer ${fmt(l.steer)} · motor ${fmt(l.motor)} · ${l.n} moments`;
      tr.append(td);
    }
    if (mn && mtl) {
      const a = mn.losses[mode].loss;
      const b = mtl.losses[mode].loss;
      const td = document.createElement('td');
      td.textContent = Number.isFinite(a) && Number.isFinite(b) && a > 0 ? `${(((b - a) / a) * 100).toFixed(1)}` : '–';
      tr.append(td);
    }
    return tr;
  });
  const thead = document.createElement('thead');
  thead.append(head);
  const tbody = document.createElement('tbody');
  tbody.append(...rows);
  table.replaceChildren(thead, tbody);
  table.dataset.rows = String(rows.length);
  updateRankings(losses, mn, mtl);
}

function th(text, color = '') {
  const el = document.createElement('th');
  if (color) {
    const sw = document.createElement('i');
    sw.className = 'swatch';
    sw.style.background = color;
    el.append(sw);
  }
  el.append(text);
  return el;
}

function updateRankings(ready, mn, mtl) {
  const first = ready[0];
  rankings.worst = first ? topFrames(errorScores(first.pred)) : [];
  rankings.disagree = mn && mtl ? topFrames(disagreementScores(mn.pred, mtl.pred)) : [];
  cursor.worst = -1;
  cursor.disagree = -1;
  const worst = root.querySelector('button[data-jump="worst"]');
  worst.disabled = !rankings.worst.length;
  worst.title = first ? `moments where ${first.name} errs most (10th step)` : 'choose a model first';
  const dis = root.querySelector('button[data-jump="disagree"]');
  dis.disabled = !rankings.disagree.length;
  dis.title = mn && mtl ? `moments where ${mn.name} and ${mtl.name} disagree most` : 'choose a MultiNet and an MTL model';
}

function jump(which) {
  const list = rankings[which];
  if (!list.length) return;
  cursor[which] = (cursor[which] + 1) % list.length;
  const frame = list[cursor[which]];
  seek(frame);
  root.querySelector('[data-jump-status]').textContent =
    `${which === 'worst' ? 'worst moment' : 'largest disagreement'} ${cursor[which] + 1} of ${list.length}: frame ${frame}`;
}

function renderModels() {
  const box = root.querySelector('[data-models]');
  box.replaceChildren();
  if (!state.models.length) {
    box.textContent = 'No trained models yet: train one in the Train tab.';
    return;
  }
  for (const m of state.models) {
    const label = document.createElement('label');
    label.className = 'model-choice';
    label.dataset.model = m.name;
    const cb = document.createElement('input');
    cb.type = 'checkbox';
    cb.value = m.name;
    cb.checked = state.chosen.includes(m.name);
    cb.disabled = Boolean(m.error);
    cb.addEventListener('change', () => choose(m.name, cb.checked));
    const sw = document.createElement('i');
    sw.className = 'swatch';
    sw.style.background = cb.checked ? modelColor(state.chosen, m.name) : 'transparent';
    const val = m.metrics && Number.isFinite(m.metrics.val_loss) ? ` · val ${m.metrics.val_loss.toFixed(4)}` : '';
    const text = document.createElement('span');
    text.textContent = `${m.name} (${m.kind}${m.epoch ? `, epoch ${m.epoch}` : ''}${val})`;
    if (m.error) text.textContent += ` — unreadable: ${m.error}`;
    label.append(cb, sw, text);
    box.append(label);
  }
}

function choose(name, on) {
  let chosen = state.chosen.filter((n) => n !== name);
  if (on) {
    if (chosen.length >= MAX_MODELS) {
      showError(new CompareError(`at most ${MAX_MODELS} models at once; untick one first`), 'choosing a model');
      renderModels();
      return;
    }
    chosen = [...chosen, name];
  }
  update({ chosen });
}

export async function refreshModels() {
  const models = await listModels();
  const known = new Set(models.map((m) => m.name));
  const chosen = state.chosen.filter((n) => known.has(n));
  update({ models, chosen: chosen.length === state.chosen.length ? state.chosen : chosen });
  return models;
}

/** Tick the first MultiNet and the first MTL model when the user has chosen none. */
export function defaultChoice() {
  if (state.chosen.length || !state.models.length) return;
  const pick = [];
  for (const kind of ['multinet', 'mtl']) {
    const m = state.models.find((x) => x.kind === kind && !x.error);
    if (m) pick.push(m.name);
  }
  if (pick.length) update({ chosen: pick });
}

export function initCompare(el) {
  root = el;
  for (const b of root.querySelectorAll('button[data-jump]')) b.addEventListener('click', () => jump(b.dataset.jump));
  subscribe(['models', 'chosen'], renderModels);
  subscribe(['predictions', 'chosen', 'signals'], renderTable);
  renderModels();
}
