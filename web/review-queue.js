// Correct next: the open run's moments worth a look first, as the server ranks them
// (multinet/review_queue.py: the first two ticked models' disagreement, or the first model's
// error where there is ground truth), a page at a time. A click moves the playhead there; "mark
// reviewed" stores a review mark in the run's labels sidecar, so the moment leaves the queue;
// "undo" takes the latest labels edit back (the sidecar has one undo stack).

import { getReviewQueue, markReviewed, undoLabels } from './api.js';
import { guarded, showError } from './errors.js';
import { loadLabels } from './labels.js';
import { modeColor } from './modes.js';
import { seek, state, subscribe } from './state.js';

const PAGE = 10;

let root;
let offset = 0;
let by = 'disagreement';
let token = 0;
let undoable = null; // the labels version after our latest mark: undo applies to it

const $ = (sel) => root.querySelector(sel);

function models() {
  return state.chosen.slice(0, by === 'disagreement' ? 2 : 1);
}

function setStatus(text, status = '') {
  const el = $('[data-queue-status]');
  el.textContent = text;
  el.dataset.status = status;
}

/** Ask the server for the current page and show it. */
export async function refreshQueue() {
  if (!root || !state.run) return;
  const names = models();
  const mine = ++token;
  if (by === 'disagreement' && names.length < 2) {
    render(null);
    setStatus('tick two models in Compare (MultiNet and MTL, say) to rank by their disagreement, or rank by error');
    return;
  }
  if (!names.length) { render(null); setStatus('tick a model in Compare'); return; }
  root.dataset.queue = 'loading';
  setStatus('computing predictions…');
  try {
    const q = await getReviewQueue(state.run, names, {
      by, offset, limit: PAGE,
      onProgress: (p) => { if (mine === token) setStatus(`computing predictions… ${Object.entries(p).map(([m, f]) => `${m} ${Math.round(f * 100)} %`).join(', ')}`); },
    });
    if (mine !== token) return;
    render(q);
  } catch (err) {
    if (mine !== token) return;
    render(null);
    setStatus(err.message, 'error');
    if (err.status !== 422) showError(err, 'loading the correct-next queue');
  }
}

function fmt(v) {
  return v === null || v === undefined ? '–' : v.toExponential(2);
}

function render(q) {
  const list = $('[data-queue-list]');
  list.replaceChildren();
  root.dataset.queue = q ? 'ready' : 'none';
  $('button[data-queue-prev]').disabled = !q || offset === 0;
  $('button[data-queue-next]').disabled = !q || offset + PAGE >= q.total;
  $('button[data-queue-undo]').disabled = undoable === null;
  if (!q) return;
  const what = by === 'disagreement' ? `disagreement of ${q.models.slice(0, 2).join(' and ')}` : `error of ${q.models[0]}`;
  setStatus(q.total
    ? `moments ${offset + 1}–${Math.min(offset + PAGE, q.total)} of ${q.total}, by ${what}; ${q.reviewed} reviewed`
    : `nothing left to review by ${what} (${q.reviewed} reviewed)`);
  for (const e of q.entries) {
    const li = document.createElement('li');
    li.dataset.queueFrame = String(e.frame);
    const go = document.createElement('button');
    go.type = 'button';
    go.className = 'queue-jump';
    go.dataset.queueJump = String(e.frame);
    const sw = document.createElement('i');
    sw.className = 'swatch';
    sw.style.background = modeColor(e.mode);
    const errors = Object.entries(e.errors).map(([m, v]) => `${m} ${fmt(v)}`).join(', ');
    go.append(sw, `frame ${e.frame} · ${by} ${fmt(e.score)}`);
    go.title = `disagreement ${fmt(e.disagreement)}; error ${errors}; mode ${e.mode}`;
    go.addEventListener('click', () => seek(e.frame));
    const done = document.createElement('button');
    done.type = 'button';
    done.dataset.queueReviewed = String(e.frame);
    done.textContent = 'mark reviewed';
    done.addEventListener('click', () => review(e.frame));
    li.append(go, done);
    list.append(li);
  }
}

async function review(frame) {
  if (!state.labels) return;
  const run = state.run;
  try {
    const r = await markReviewed(run, { start: frame, stop: frame + 1, version: state.labels.version });
    undoable = r.version;
    setStatus(`frame ${frame} marked reviewed (labels version ${r.version})`, 'saved');
  } catch (err) {
    showError(err, `marking frame ${frame} reviewed`);
  }
  await guarded('reloading the labels', () => loadLabels(run));
  await refreshQueue();
}

async function undo() {
  if (undoable === null || !state.labels) return;
  const run = state.run;
  if (state.labels.version !== undoable) { // another edit came after the mark: undo would take that
    const why = `the labels changed since the mark (version ${state.labels.version}, not ${undoable}): undo in the Labels tab`;
    undoable = null;
    await refreshQueue();
    setStatus(why, 'error');
    return;
  }
  try {
    await undoLabels(run, state.labels.version);
    undoable = null;
  } catch (err) {
    showError(err, 'undoing the latest review mark');
  }
  await guarded('reloading the labels', () => loadLabels(run));
  await refreshQueue();
}

export function initReviewQueue(el) {
  root = el;
  root.innerHTML = `
    <p class="hint">Moments worth a look first: where the two ticked models disagree most (no
      ground truth needed), or where the first is most wrong. Each bad stretch is listed once.</p>
    <div class="row">
      <label>rank by <select data-queue-by aria-label="rank by">
        <option value="disagreement">disagreement</option><option value="error">error</option>
      </select></label>
      <button type="button" data-queue-prev>◂ prev</button>
      <button type="button" data-queue-next>next ▸</button>
      <button type="button" data-queue-undo title="take back the latest review mark">Undo</button>
    </div>
    <ol class="queue" data-queue-list></ol>
    <p class="status" data-queue-status></p>`;
  $('[data-queue-by]').addEventListener('change', (e) => { by = e.target.value; offset = 0; refreshQueue(); });
  $('button[data-queue-prev]').addEventListener('click', () => { offset = Math.max(0, offset - PAGE); refreshQueue(); });
  $('button[data-queue-next]').addEventListener('click', () => { offset += PAGE; refreshQueue(); });
  $('button[data-queue-undo]').addEventListener('click', undo);
  subscribe('run', () => { offset = 0; undoable = null; refreshQueue(); });
  subscribe('chosen', () => { offset = 0; refreshQueue(); });
  render(null);
}
