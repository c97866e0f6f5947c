// Comparing models on the open run: pick models and a split, see the server's loss per behavioral
// mode (the paper's validation loss, the numbers of `multinet-view evaluate`), and jump to the
// moments where a model errs most (saying which) and where two models disagree most.
// The numbers come from `GET /scores`; this module only asks for them and draws them
// (scores.js formats them). It waits until every ticked model's whole-run prediction is ready or
// failed, so a failed model is shown once with its reason and the others are still scored.

import { getScores, listModels } from './api.js';
import { guarded, showError } from './errors.js';
import { modeColor, modelColor, setModelColors } from './modes.js';
import {
  SPLITS, disagreementMoments, jumpText, pendingText, scoreTable, scoresRequest, splitLabel,
  worstMoments,
} from './scores.js';
import { seek, state, subscribe, update } from './state.js';

const MAX_MODELS = 8;

export class CompareError extends Error {
  constructor(message) {
    super(message);
    this.name = 'CompareError';
  }
}

let root;
let scores = null; // the latest 200 answer of /scores for `asked`
let scoresError = null; // the reason /scores itself failed (once)
let asked = ''; // the request key of `scores` or of the request in flight
let controller = null;
let rankings = { worst: [], disagree: [] };
const cursor = { worst: -1, disagree: -1 };

/** Ask the server for the scores of the ready models (once per run, models, split and labels). */
function refreshScores() {
  const wanted = scoresRequest(state.run, state.chosen, state.predictions, state.split);
  if (!wanted) {
    if (controller) controller.abort();
    controller = null;
    asked = '';
    scores = null;
    scoresError = null;
    root.dataset.scores = 'waiting';
    render();
    return;
  }
  const { key, models } = wanted;
  if (key === asked) return;
  if (controller) controller.abort();
  controller = new AbortController();
  asked = key;
  scores = null;
  scoresError = null;
  render();
  const mine = controller;
  getScores(state.run, models, state.split, { signal: mine.signal })
    .then((data) => { if (asked === key) { scores = data; update({ scores: data }); } })
    .catch((err) => {
      if (err.name === 'AbortError' || asked !== key) return;
      scoresError = err.message;
    })
    .finally(() => { if (asked === key) { root.dataset.scores = scoresError ? 'error' : 'ready'; render(); } });
  root.dataset.scores = 'computing';
}

function renderStatus() {
  const status = root.querySelector('[data-compare-status]');
  status.replaceChildren();
  for (const name of state.chosen) {
    const p = state.predictions.get(name);
    if (p && p.status === 'ready') continue;
    const div = document.createElement('div');
    div.className = 'pending';
    if (p && p.status === 'error') {
      div.classList.add('error-text');
      div.dataset.failed = name;
      div.textContent = pendingText(name, p);
    } else {
      div.innerHTML = '<span class="spinner" aria-hidden="true"></span>';
      div.append(pendingText(name, p));
      div.dataset.computing = name;
    }
    status.append(div);
  }
  if (scoresError) {
    const div = document.createElement('div');
    div.className = 'pending error-text';
    div.dataset.failed = 'scores';
    div.textContent = `scores: ${scoresError}`;
    status.append(div);
  }
}

function renderTable() {
  const table = root.querySelector('[data-error-table]');
  const note = root.querySelector('[data-split-note]');
  root.querySelector('[data-split-name]').textContent = splitLabel(state.split);
  if (!scores) {
    table.replaceChildren();
    table.dataset.rows = '0';
    note.textContent = '';
    delete table.dataset.split;
    return;
  }
  const t = scoreTable(scores, state.chosen);
  const head = document.createElement('tr');
  head.append(th('mode'), ...t.columns.map((c) => th(c.name, c.color || modelColor(c.name))));
  if (t.hasDelta) head.append(th('ΔLoss %'));
  const rows = t.rows.map((row) => {
    const tr = document.createElement('tr');
    tr.dataset.mode = row.mode;
    const label = th(row.mode, row.mode === 'all' ? '' : modeColor(row.mode));
    label.title = `${row.n} moments`;
    tr.append(label);
    for (const cell of row.cells) {
      const td = document.createElement('td');
      td.textContent = cell.text;
      td.title = cell.title;
      td.dataset.model = cell.model;
      td.dataset.loss = cell.loss === null || cell.loss === undefined ? '' : String(cell.loss);
      tr.append(td);
    }
    if (row.delta) {
      const td = document.createElement('td');
      td.textContent = row.delta.text;
      td.dataset.delta = row.delta.value === null ? '' : String(row.delta.value);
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
  table.dataset.split = scores.split;
  note.textContent = t.note || '';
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

function renderRankings() {
  rankings.worst = scores ? worstMoments(scores, state.chosen) : [];
  const dis = scores ? disagreementMoments(scores) : null;
  rankings.disagree = dis ? dis.top : [];
  cursor.worst = -1;
  cursor.disagree = -1;
  const worst = root.querySelector('button[data-jump="worst"]');
  worst.disabled = !rankings.worst.length;
  worst.title = scores ? `moments where the compared models err most (10th step, ${splitLabel(state.split)})` : 'choose a model first';
  const button = root.querySelector('button[data-jump="disagree"]');
  button.disabled = !rankings.disagree.length;
  button.title = dis ? `moments where ${dis.models[0]} and ${dis.models[1]} disagree most` : 'choose two models';
  button.textContent = dis ? `Largest ${dis.models[0]}/${dis.models[1]} disagreement ▸` : 'Largest disagreement ▸';
  root.querySelector('[data-jump-status]').textContent = '';
}

function render() {
  renderStatus();
  renderTable();
  renderRankings();
}

function jump(which) {
  const list = rankings[which];
  if (!list.length) return;
  cursor[which] = (cursor[which] + 1) % list.length;
  seek(list[cursor[which]].frame);
  root.querySelector('[data-jump-status]').textContent = jumpText(which, cursor[which], list);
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
    sw.style.background = cb.checked ? modelColor(m.name) : 'transparent';
    const val = m.metrics && Number.isFinite(m.metrics.val_loss) ? ` · val ${m.metrics.val_loss.toFixed(4)}` : '';
    const text = document.createElement('span');
    text.textContent = `${m.name} (${m.kind}${m.epoch ? `, epoch ${m.epoch}` : ''}${val})`;
    if (m.error) text.textContent += ` — unreadable: ${m.error}`;
    label.append(cb, sw, text);
    if (m.labels_changed) label.append(staleNote(m));
    box.append(label);
  }
}

/** The server's provenance check: the labels this model learned from differ now. */
function staleNote(m) {
  const note = document.createElement('span');
  note.className = 'stale-note';
  note.dataset.stale = 'true';
  note.textContent = 'labels changed since training';
  note.title = `relabelled since this model was trained: ${m.changed_runs.join(', ')}`;
  return note;
}

/** After a label edit, ask whether any model went stale (or current again, after an undo). */
async function recheckStale() {
  const models = await listModels();
  const flags = (list) => list.map((m) => `${m.name}:${m.labels_changed}`).join(',');
  if (flags(models) !== flags(state.models)) {
    state.models = models;
    renderModels();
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
  setModelColors(models);
  const known = new Set(models.map((m) => m.name));
  const chosen = state.chosen.filter((n) => known.has(n));
  update({ models, chosen: chosen.length === state.chosen.length ? state.chosen : chosen });
  return models;
}

const REMEMBERED = 'multinet-view:compared'; // localStorage: the models last compared

/**
 * When the user has chosen none: the models compared last time (this browser), else the shipped
 * sample models, else the first MultiNet and the first MTL model (never a model picked only
 * because its name sorts first when a shipped or remembered one exists).
 */
export function defaultChoice() {
  if (state.chosen.length || !state.models.length) return;
  const usable = state.models.filter((m) => !m.error);
  const known = new Set(usable.map((m) => m.name));
  const remembered = readRemembered().filter((n) => known.has(n));
  if (remembered.length) { update({ chosen: remembered }); return; }
  const shipped = usable.filter((m) => m.shipped);
  const pick = [];
  for (const kind of ['multinet', 'mtl']) {
    const m = shipped.find((x) => x.kind === kind) || usable.find((x) => x.kind === kind);
    if (m) pick.push(m.name);
  }
  if (pick.length) update({ chosen: pick });
}

function readRemembered() {
  try {
    const list = JSON.parse(localStorage.getItem(REMEMBERED) || '[]');
    return Array.isArray(list) ? list.filter((n) => typeof n === 'string').slice(0, MAX_MODELS) : [];
  } catch {
    return []; // storage off or a value this page did not write: nothing remembered
  }
}

function remember(chosen) {
  if (!chosen.length) return;
  try { localStorage.setItem(REMEMBERED, JSON.stringify(chosen)); } catch { /* storage off */ }
}

function initSplit() {
  const select = root.querySelector('select[data-split]');
  select.replaceChildren(...SPLITS.map((s) => new Option(s.label, s.value)));
  select.value = state.split;
  select.addEventListener('change', () => update({ split: select.value }));
  subscribe('split', () => { select.value = state.split; });
}

export function initCompare(el) {
  root = el;
  for (const b of root.querySelectorAll('button[data-jump]')) b.addEventListener('click', () => jump(b.dataset.jump));
  initSplit();
  subscribe(['models', 'chosen'], renderModels);
  subscribe('chosen', remember);
  subscribe(['predictions', 'chosen', 'split', 'run'], refreshScores);
  let seen = '';
  subscribe('labels', (labels) => {
    const now = `${state.run}@${labels ? labels.version : ''}`;
    if (seen.startsWith(`${state.run}@`) && seen !== now) guarded('checking which models are stale', recheckStale);
    seen = now;
  });
  renderModels();
  render();
}
