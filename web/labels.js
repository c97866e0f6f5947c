// Labelling behavioral modes: pick frames on the timeline, press a mode, see the bands change at
// once; the edit is saved through the API on the labels version it was made on. When someone
// else changed the labels first (409), the page says so, reloads theirs and drops the guess.

import { ApiError, editLabels, getLabels, undoLabels } from './api.js';
import { guarded, showError, toast } from './errors.js';
import { modeColor } from './modes.js';
import { reloadPredictions } from './predictions.js';
import { showPredictionProgress } from './progress.js';
import { refreshRuns } from './runs.js';
import { redrawBands, setSelection } from './timeline.js';
import { forgetPaths } from './moment.js';
import { modeNames, notify, state, subscribe, update } from './state.js';

let root;
let busy = false;

export class LabelsError extends Error {
  constructor(message) {
    super(message);
    this.name = 'LabelsError';
  }
}

/** Per-frame behavioral array from the server's segments. */
function applySegments(segments) {
  const names = modeNames();
  const b = state.signals.behavioral;
  for (const s of segments) b.fill(names.indexOf(s.mode), s.start, s.stop);
}

function adopt(labels) {
  update({ labels });
  applySegments(labels.segments);
  state.signals.labels_version = labels.version;
  notify('signals');
  redrawBands();
}

const staleMessage = (err) =>
  `Someone else changed the labels of this run first (${err.message.split(';')[0]}). Their labels are shown now: make your edit again.`;

async function afterConflict(err) {
  toast(staleMessage(err), { kind: 'error', title: 'Labels changed elsewhere' });
  root.querySelector('[data-labels-status]').textContent = 'reloaded after a conflict';
  const fresh = await guarded('reloading the labels', () => getLabels(state.run));
  if (fresh) adopt(fresh);
}

async function save(mode) {
  const sel = state.selection;
  if (!sel) {
    showError(new LabelsError('select frames on the timeline first (drag on the strip under the bands)'), 'labelling');
    return;
  }
  if (busy || !state.labels) return;
  busy = true;
  const names = modeNames();
  const before = state.signals.behavioral.slice(sel.start, sel.stop);
  state.signals.behavioral.fill(names.indexOf(mode), sel.start, sel.stop); // shown at once
  notify('signals');
  redrawBands();
  setStatus('saving…', 'saving');
  try {
    const labels = await editLabels(state.run, { start: sel.start, stop: sel.stop, mode, version: state.labels.version });
    adopt(labels);
    setStatus(`saved: frames ${sel.start}–${sel.stop - 1} are ${mode} (version ${labels.version})`, 'saved');
    afterChange();
  } catch (err) {
    state.signals.behavioral.set(before, sel.start);
    notify('signals');
    redrawBands();
    setStatus('not saved', 'error');
    if (err instanceof ApiError && err.status === 409) await afterConflict(err);
    else showError(err, 'saving the labels');
  } finally {
    busy = false;
    render();
  }
}

async function undo() {
  if (busy || !state.labels) return;
  busy = true;
  setStatus('undoing…', 'saving');
  try {
    const labels = await undoLabels(state.run, state.labels.version);
    adopt(labels);
    setStatus(`undone (version ${labels.version})`, 'saved');
    afterChange();
  } catch (err) {
    setStatus('not undone', 'error');
    if (err instanceof ApiError && err.status === 409 && /changed/.test(err.message)) await afterConflict(err);
    else showError(err, 'undoing the last label edit');
  } finally {
    busy = false;
    render();
  }
}

function afterChange() {
  reloadPredictions(); // MultiNet's input includes the mode: its predictions change
  forgetPaths();
  guarded('listing the runs', refreshRuns); // the run list's mode bar shows the new modes
}

function setStatus(text, status) {
  const el = root.querySelector('[data-labels-status]');
  el.textContent = text;
  el.dataset.status = status;
}

function render() {
  if (!root) return;
  const sel = state.selection;
  const rate = (state.detail && state.detail.frame_rate) || 30;
  root.querySelector('[data-selection]').textContent = sel
    ? `frames ${sel.start}–${sel.stop - 1} (${((sel.stop - sel.start) / rate).toFixed(2)} s)`
    : 'nothing selected: drag on the timeline strip, or press [ and ] at the playhead';
  for (const b of root.querySelectorAll('button[data-mode]')) b.disabled = !sel || busy || !state.labels;
  const edits = (state.labels && state.labels.edits) || [];
  root.querySelector('button[data-undo]').disabled = busy || !edits.length;
  root.querySelector('[data-labels-version]').textContent = state.labels ? `version ${state.labels.version}` : '';
  const ol = root.querySelector('[data-edits]');
  ol.replaceChildren(...edits.slice().reverse().map((e) => {
    const li = document.createElement('li');
    const sw = document.createElement('i');
    sw.className = 'swatch';
    sw.style.background = modeColor(e.mode);
    li.append(sw, `${e.start}–${e.stop - 1} → ${e.mode}`);
    return li;
  }));
}

function buildButtons() {
  const box = root.querySelector('[data-mode-buttons]');
  box.replaceChildren(...modeNames().map((mode, i) => {
    const b = document.createElement('button');
    b.type = 'button';
    b.dataset.mode = mode;
    b.className = 'mode-button';
    b.style.setProperty('--mode', modeColor(mode));
    b.textContent = `${mode} (${i + 1})`;
    b.title = `set the selected frames to ${mode} (key ${i + 1})`;
    b.addEventListener('click', () => save(mode));
    return b;
  }));
}

/** Keys: [ and ] set the range at the playhead, 1-3 set a mode, Ctrl/Cmd+Z undoes. */
export function labelKey(e) {
  if (e.key === '[') { markRange('start'); return true; }
  if (e.key === ']') { markRange('stop'); return true; }
  if ((e.ctrlKey || e.metaKey) && e.key.toLowerCase() === 'z') { undo(); return true; }
  const n = Number.parseInt(e.key, 10);
  const names = modeNames();
  if (n >= 1 && n <= names.length && state.selection && !e.ctrlKey && !e.metaKey) { save(names[n - 1]); return true; }
  if (e.key === 'Escape' && state.selection) { update({ selection: null }); return true; }
  return false;
}

function markRange(end) {
  const sel = state.selection || { start: state.frame, stop: state.frame + 1 };
  if (end === 'start') setSelection(state.frame, Math.max(sel.stop, state.frame + 1));
  else setSelection(Math.min(sel.start, state.frame), state.frame + 1);
}

export async function loadLabels(run) {
  const labels = await getLabels(run);
  if (run === state.run) update({ labels });
}

export function initLabels(el) {
  root = el;
  root.querySelector('button[data-undo]').addEventListener('click', undo);
  root.querySelector('button[data-clear]').addEventListener('click', () => update({ selection: null }));
  subscribe(['selection', 'labels'], render);
  showPredictionProgress(root.querySelector('[data-labels-predictions]'));
  subscribe('signals', () => { if (!root.querySelector('button[data-mode]')) buildButtons(); render(); });
  subscribe('run', () => { buildButtons(); setStatus('', ''); });
  render();
}
