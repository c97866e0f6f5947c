// Following a job: Server-Sent Events from /jobs/{id}/events, one Job JSON per change, ending
// with `event: end`. A job card shows its state, a progress bar, the message and a Cancel button;
// a failed job shows the tail of its log, so the reason is always on screen.

import { cancelJob, getJob, jobEventsUrl } from './api.js';
import { guarded, showError, toast } from './errors.js';

const FINAL = new Set(['succeeded', 'failed', 'cancelled']);

export class JobError extends Error {
  constructor(message) {
    super(message);
    this.name = 'JobError';
  }
}

/**
 * Follow a job until it ends; `onUpdate(job)` on every change. Resolves with the final job.
 * If the event stream breaks, falls back to polling, so progress never silently stops.
 */
export function followJob(id, onUpdate) {
  return new Promise((resolve) => {
    let done = false;
    const finish = (job) => {
      if (done) return;
      done = true;
      onUpdate(job);
      resolve(job);
    };
    const source = new EventSource(jobEventsUrl(id));
    const handle = (e) => {
      const job = JSON.parse(e.data);
      if (FINAL.has(job.state)) {
        source.close();
        finish(job);
      } else {
        onUpdate(job);
      }
    };
    source.addEventListener('progress', handle);
    source.addEventListener('end', handle);
    source.onmessage = handle;
    source.onerror = () => {
      if (done) return;
      source.close();
      poll(id, onUpdate).then(finish);
    };
  });
}

async function poll(id, onUpdate) {
  for (;;) {
    let job;
    try {
      job = await getJob(id);
    } catch (err) {
      if (err.offline) { // the banner says so; the job goes on in the server: ask again
        await new Promise((r) => setTimeout(r, 1000));
        continue;
      }
      showError(err, `following job ${id}`);
      return { id, state: 'failed', progress: 0, message: err.message };
    }
    if (FINAL.has(job.state)) return job;
    onUpdate(job);
    await new Promise((r) => setTimeout(r, 1000));
  }
}

/**
 * A new card is where the user looks next: scroll the panel holding it (not the page, which
 * would push the timeline away) so the card's top is in view, with room below it to grow.
 */
function bringIntoView(card) {
  let scroller = card.parentElement;
  while (scroller && !/(auto|scroll)/.test(getComputedStyle(scroller).overflowY)) scroller = scroller.parentElement;
  if (!scroller) return;
  const c = card.getBoundingClientRect();
  const s = scroller.getBoundingClientRect();
  if (c.top >= s.top && c.top + Math.max(c.height, 160) <= s.bottom) return; // in view, room to grow
  scroller.scrollTop += c.top - s.top - 8;
}

/** A card for a job inside `container`; returns {update(job), element}. */
export function jobCard(container, job, title) {
  const card = document.createElement('div');
  card.className = 'job-card';
  card.dataset.job = job.id;
  const head = document.createElement('div');
  head.className = 'job-head';
  const name = document.createElement('strong');
  name.textContent = title;
  const state = document.createElement('span');
  state.className = 'job-state';
  const cancel = document.createElement('button');
  cancel.type = 'button';
  cancel.textContent = 'Cancel';
  cancel.dataset.cancel = job.id;
  cancel.addEventListener('click', async () => {
    cancel.disabled = true;
    const j = await guarded('cancelling the job', () => cancelJob(job.id));
    if (j) update(j);
    else cancel.disabled = false;
  });
  head.append(name, state, cancel);
  const bar = document.createElement('progress');
  bar.max = 1;
  bar.value = 0;
  const message = document.createElement('div');
  message.className = 'job-message';
  const log = document.createElement('pre');
  log.className = 'job-log';
  log.hidden = true;
  card.append(head, bar, message, log);
  container.prepend(card);
  bringIntoView(card);

  function update(j) {
    card.dataset.state = j.state;
    card.dataset.progress = String(j.progress);
    state.textContent = j.state;
    state.dataset.state = j.state;
    bar.value = j.progress || 0;
    message.textContent = j.message || '';
    cancel.hidden = FINAL.has(j.state);
    if (j.state === 'failed') {
      log.hidden = false;
      log.textContent = j.log_tail || '(no log)';
    }
  }
  update(job);
  return { update, element: card };
}

/** Tell the user how a job ended (a toast), and whether it succeeded. */
export function announce(job, what) {
  if (job.state === 'succeeded') {
    toast(`${what} finished`, { kind: 'info' });
    return true;
  }
  if (job.state === 'failed') {
    showError(new JobError(`${job.message || 'failed'}${job.log_tail ? ` — ${lastLine(job.log_tail)}` : ''}`), what);
  } else {
    toast(`${what} ${job.state}`, { kind: 'info' });
  }
  return false;
}

const lastLine = (text) => text.trim().split('\n').filter(Boolean).pop() || '';
