// The runs of the workspace: a thumbnail, duration, the share of each behavioral mode,
// corrections and autonomy, one row each; a click opens the run. Unreadable runs are listed with
// their reason. The filter form above the list asks the server (GET /runs with its query), which
// filters, searches and sorts; with no filter the full list (state.runs) is shown as it is.

import { findRuns, listRuns, thumbnailUrl } from './api.js';
import { guarded } from './errors.js';
import { modeColor } from './modes.js';
import { state, subscribe, update } from './state.js';

let list;
let form;
let onOpen = () => {};
let shown = null; // the filtered list; null: no filter, state.runs is shown
let asking = 0;
const SEARCH_DELAY_MS = 200;

const fmtDuration = (s) => (s >= 60 ? `${Math.floor(s / 60)} min ${Math.round(s % 60)} s` : `${s.toFixed(1)} s`);

function modeBar(run) {
  const bar = document.createElement('div');
  bar.className = 'mode-bar';
  const total = Object.values(run.mode_seconds).reduce((a, b) => a + b, 0) || 1;
  const parts = [];
  for (const [mode, seconds] of Object.entries(run.mode_seconds)) {
    if (seconds <= 0) continue;
    const part = document.createElement('i');
    part.style.background = modeColor(mode);
    part.style.width = `${(100 * seconds) / total}%`;
    part.title = `${mode}: ${seconds.toFixed(1)} s`;
    bar.append(part);
    parts.push(`${mode} ${Math.round((100 * seconds) / total)}%`);
  }
  bar.title = parts.join(', ');
  return bar;
}

/** A run's name with a break opportunity after each _ - . (never mid-word, unless it must). */
function nameNodes(text) {
  const nodes = [];
  for (const part of text.split(/(?<=[_\-.])/)) {
    if (nodes.length) nodes.push(document.createElement('wbr'));
    nodes.push(document.createTextNode(part));
  }
  return nodes;
}

function row(run) {
  const li = document.createElement('li');
  li.dataset.run = run.name;
  const button = document.createElement('button');
  button.type = 'button';
  button.className = 'run-row';
  if (!run.error) {
    const img = document.createElement('img');
    img.className = 'run-thumb';
    img.loading = 'lazy'; // 500 rows ask only for the thumbnails in view
    img.decoding = 'async';
    img.alt = '';
    img.width = 84;
    img.height = 47;
    img.src = thumbnailUrl(run.name);
    button.append(img);
  }
  const name = document.createElement('span');
  name.className = 'run-name';
  name.append(...nameNodes(run.name));
  name.title = run.name;
  button.append(name);
  if (run.error) {
    li.classList.add('run-broken');
    const why = document.createElement('span');
    why.className = 'run-error';
    why.textContent = run.error;
    button.append(why);
    button.disabled = true;
    button.title = `this run cannot be read: ${run.error}`;
  } else {
    const facts = document.createElement('span');
    facts.className = 'run-facts';
    const autonomy = run.autonomy === null ? 'expert only' : `autonomy ${run.autonomy.toFixed(1)}%`;
    const corr = `${run.corrections} correction${run.corrections === 1 ? '' : 's'}`;
    const where = [run.condition, run.created ? run.created.slice(0, 10) : ''].filter(Boolean).join(' · ');
    facts.textContent = `${fmtDuration(run.duration_s)} · ${corr} · ${autonomy}${where ? ` · ${where}` : ''}`;
    facts.dataset.autonomy = run.autonomy === null ? '' : String(run.autonomy);
    button.append(modeBar(run), facts);
    button.addEventListener('click', () => onOpen(run.name));
  }
  li.append(button);
  return li;
}

function render() {
  const runs = shown || state.runs;
  list.replaceChildren(...runs.map(row));
  if (!runs.length) {
    const li = document.createElement('li');
    li.className = 'empty';
    li.textContent = shown
      ? 'No run matches the filter.'
      : 'No runs in this workspace yet. Make some with “multinet-view sample WORKSPACE”, or start a Sample job.';
    list.append(li);
  }
  const count = list.closest('aside').querySelector('[data-runs-count]');
  if (count) count.textContent = shown ? `${shown.length} of ${state.runs.length}` : `${state.runs.length}`;
  list.dataset.shown = String(runs.length);
  markOpen();
}

/** GET /runs' parameters for what the form asks ({} when it asks nothing). */
export function queryOf(values) {
  const q = {};
  for (const key of ['q', 'mode', 'condition', 'source', 'created_from', 'created_to']) {
    if (values[key]) q[key] = values[key];
  }
  if (values.autonomy === 'expert') q.expert = 'true';
  else if (values.autonomy) [q.autonomy_min, q.autonomy_max] = values.autonomy.split('-');
  if (values.sort && values.sort !== 'name') [q.sort, q.order] = values.sort.split(':');
  if (q.sort && !q.order) q.order = 'asc';
  return q;
}

async function applyFilter() {
  const token = ++asking;
  const query = queryOf(Object.fromEntries(new FormData(form)));
  list.dataset.filtering = 'true';
  const runs = Object.keys(query).length ? await guarded('filtering the runs', () => findRuns(query)) : null;
  if (token !== asking) return;
  delete list.dataset.filtering;
  shown = runs;
  render();
}

/** The form's choices of mode, condition and source: the values the workspace's runs have. */
function fillChoices() {
  const values = (get) => [...new Set(state.runs.filter((r) => !r.error).flatMap(get).filter(Boolean))].sort();
  const fill = (name, options) => {
    const select = form.elements[name];
    const keep = select.value;
    select.replaceChildren(select.options[0], ...options.map((v) => new Option(v, v)));
    select.value = options.includes(keep) ? keep : '';
  };
  fill('mode', values((r) => Object.keys(r.mode_seconds)));
  fill('condition', values((r) => [r.condition]));
  fill('source', values((r) => [r.source]));
}

function markOpen() {
  for (const li of list.querySelectorAll('li[data-run]')) {
    li.classList.toggle('open', li.dataset.run === state.run);
    li.querySelector('button').setAttribute('aria-current', li.dataset.run === state.run ? 'true' : 'false');
  }
}

export async function refreshRuns() {
  const runs = await listRuns();
  update({ runs });
  list.dataset.loaded = 'true';
  return runs;
}

export function initRuns(root, open) {
  list = root.querySelector('[data-runs]');
  form = root.querySelector('[data-run-filter]');
  onOpen = open;
  subscribe('runs', () => {
    fillChoices();
    if (shown) applyFilter();
    else render();
  });
  subscribe('run', markOpen);
  let timer = 0;
  form.addEventListener('submit', (ev) => ev.preventDefault());
  form.addEventListener('change', () => applyFilter());
  form.elements.q.addEventListener('input', () => {
    clearTimeout(timer);
    timer = setTimeout(applyFilter, SEARCH_DELAY_MS);
  });
}
