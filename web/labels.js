// Labelling behavioral modes: pick frames on the timeline, press a mode, see the bands change at
// once; the edit is saved through the API on the labels version it was made on. When someone
// else changed the labels first (409), the page says so, reloads theirs and drops the guess.
// The same selection can be excluded from the data (X, with an optional reason) or taken back
// in (Shift+X); the timeline hatches excluded frames (exclusions.js). One undo for every kind.

import { ApiError, editLabels, excludeFrames, getLabels, undoLabels } from './api.js';
import { guarded, showError, toast } from './errors.js';
import { excludedColor, modeColor } from './modes.js';
import { reloadPredictions } from './predictions.js';
import { showPredictionProgress } from './progress.js';
import { refreshRuns } from './runs.js';
import { redrawBands, setSelection } from './timeline.js';
import { forgetPaths } from './moment.js';
import { modeNames, notify, seek, state, subscribe, update } from './state.js';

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

/** The selection, or null after saying how to make one. */
function selected(what) {
  if (!state.selection) {
    showError(new LabelsError('select frames on the timeline first (drag on the strip under the bands)'), what);
  }
  return state.selection;
}

/** Save one edit made on the shown version: `request(version)` answers the new labels. */
async function commit(request, { saved, what, revert = () => {} }) {
  busy = true;
  setStatus('saving…', 'saving');
  try {
    const labels = await request(state.labels.version);
    adopt(labels);
    setStatus(saved(labels), 'saved');
    afterChange();
  } catch (err) {
    revert();
    setStatus('not saved', 'error');
    if (err instanceof ApiError && err.status === 409) await afterConflict(err);
    else showError(err, what);
  } finally {
    busy = false;
    render();
  }
}

async function save(mode) {
  const sel = selected('labelling');
  if (!sel || busy || !state.labels) return;
  const names = modeNames();
  const before = state.signals.behavioral.slice(sel.start, sel.stop);
  state.signals.behavioral.fill(names.indexOf(mode), sel.start, sel.stop); // shown at once
  notify('signals');
  redrawBands();
  await commit((version) => editLabels(state.run, { start: sel.start, stop: sel.stop, mode, version }), {
    saved: (labels) => `saved: frames ${sel.start}–${sel.stop - 1} are ${mode} (version ${labels.version})`,
    what: 'saving the labels',
    revert: () => {
      state.signals.behavioral.set(before, sel.start);
      notify('signals');
      redrawBands();
    },
  });
}

/** Exclude the selected frames from the data (with the reason typed), or take them back in. */
async function saveExclusion(include) {
  const sel = selected(include ? 'including frames' : 'excluding frames');
  if (!sel || busy || !state.labels) return;
  const box = root.querySelector('[data-exclusion-reason]');
  const reason = include ? '' : box.value.trim();
  const frames = `frames ${sel.start}–${sel.stop - 1}`;
  await commit((version) => excludeFrames(state.run, { start: sel.start, stop: sel.stop, reason, include, version }), {
    saved: (labels) => {
      // The reason belongs to this exclusion: the box empties once it is saved, so the next
      // exclusion never inherits it silently (a refused save keeps the text to try again).
      if (!include) box.value = '';
      return include
        ? `saved: ${frames} are back in the data (version ${labels.version})`
        : `saved: ${frames} excluded from training and evaluation${reason ? ` (${reason})` : ''} (version ${labels.version})`;
    },
    what: include ? 'including frames' : 'excluding frames',
  });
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
  for (const b of root.querySelectorAll('button[data-mode], button[data-exclude], button[data-include]')) b.disabled = !sel || busy || !state.labels;
  const edits = (state.labels && state.labels.edits) || [];
  root.querySelector('button[data-undo]').disabled = busy || !edits.length;
  root.querySelector('[data-labels-version]').textContent = state.labels ? `version ${state.labels.version}` : '';
  const ol = root.querySelector('[data-edits]');
  ol.replaceChildren(...edits.slice().reverse().map((e) => {
    const li = document.createElement('li');
    li.dataset.kind = e.kind || 'mode';
    const sw = document.createElement('i');
    sw.className = 'swatch';
    sw.style.background = e.kind === 'exclude' ? excludedColor() : modeColor(e.mode);
    li.append(sw, `${e.start}–${e.stop - 1} ${editText(e)}`);
    return li;
  }));
  renderExclusions();
}

function editText(e) {
  if (e.kind === 'exclude') return `excluded${e.reason ? ` (${e.reason})` : ''}`;
  if (e.kind === 'include') return 'taken back in';
  if (e.kind === 'review') return e.reviewed ? 'reviewed' : 'not reviewed';
  return `→ ${e.mode}`;
}

/** The excluded ranges, each a link to its first frame. */
function renderExclusions() {
  const list = root.querySelector('[data-exclusions]');
  const ranges = (state.labels && state.labels.exclusions) || [];
  list.replaceChildren(...ranges.map((r) => {
    const li = document.createElement('li');
    li.dataset.exclusion = `${r.start}-${r.stop}`;
    const b = document.createElement('button');
    b.type = 'button';
    b.className = 'link';
    b.textContent = `${r.start}–${r.stop - 1}${r.reason ? `: ${r.reason}` : ''}`;
    b.title = 'go to the first excluded frame';
    b.addEventListener('click', () => seek(r.start));
    li.append(b);
    return li;
  }));
  root.querySelector('[data-exclusions-empty]').hidden = ranges.length > 0;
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

/** Keys: [ and ] set the range at the playhead, 1-3 set a mode, X excludes the range and
 * Shift+X takes it back in, Ctrl/Cmd+Z undoes. */
export function labelKey(e) {
  if (e.key.toLowerCase() === 'x' && !e.ctrlKey && !e.metaKey) { saveExclusion(e.shiftKey); return true; }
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
  root.querySelector('button[data-exclude]').addEventListener('click', () => saveExclusion(false));
  root.querySelector('[data-exclusion-reason]').addEventListener('keydown', (e) => {
    if (e.key !== 'Enter') return;
    e.target.blur(); // the keys are the timeline's again
    saveExclusion(false);
  });
  root.querySelector('button[data-include]').addEventListener('click', () => saveExclusion(true));
  subscribe(['selection', 'labels'], render);
  showPredictionProgress(root.querySelector('[data-labels-predictions]'));
  subscribe('signals', () => { if (!root.querySelector('button[data-mode]')) buildButtons(); render(); });
  subscribe('run', () => { buildButtons(); setStatus('', ''); });
  render();
}
