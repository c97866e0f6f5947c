// The runs of the workspace: duration, the share of each behavioral mode, corrections and
// autonomy, one row each; a click opens the run. Unreadable runs are listed with their reason.

import { listRuns } from './api.js';
import { modeColor } from './modes.js';
import { state, subscribe, update } from './state.js';

let list;
let onOpen = () => {};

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
    facts.textContent = `${fmtDuration(run.duration_s)} · ${corr} · ${autonomy}`;
    facts.dataset.autonomy = run.autonomy === null ? '' : String(run.autonomy);
    button.append(modeBar(run), facts);
    button.addEventListener('click', () => onOpen(run.name));
  }
  li.append(button);
  return li;
}

function render() {
  list.replaceChildren(...state.runs.map(row));
  if (!state.runs.length) {
    const li = document.createElement('li');
    li.className = 'empty';
    li.textContent = 'No runs in this workspace yet. Make some with “multinet-view sample WORKSPACE”, or start a Sample job.';
    list.append(li);
  }
  markOpen();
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
  onOpen = open;
  subscribe('runs', render);
  subscribe('run', markOpen);
}
