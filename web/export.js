// Export: the open run, with the compared models' predictions, as a Rerun recording (.rrd) made
// by a server job, then downloaded. Recordings already in the workspace are listed too.

import { listRecordings, recordingUrl, startExport } from './api.js';
import { guarded } from './errors.js';
import { announce, followJob, jobCard } from './jobs.js';
import { state, subscribe } from './state.js';

let root;

const fmtSize = (n) => (n > 1e6 ? `${(n / 1e6).toFixed(1)} MB` : `${Math.max(1, Math.round(n / 1e3))} kB`);

function downloadLink(rec) {
  const a = document.createElement('a');
  a.href = recordingUrl(rec.name);
  a.download = rec.name;
  a.textContent = `${rec.name} (${fmtSize(rec.size)})`;
  a.dataset.recording = rec.name;
  return a;
}

export async function refreshRecordings() {
  const recs = await listRecordings();
  const ul = root.querySelector('[data-recordings]');
  ul.replaceChildren(...recs.map((r) => {
    const li = document.createElement('li');
    li.append(downloadLink(r), ` · ${r.modified.replace('T', ' ').slice(0, 19)}`);
    if (state.run && r.name === `${state.run}.rrd`) li.classList.add('current');
    return li;
  }));
  if (!recs.length) ul.textContent = 'none yet';
  return recs;
}

async function exportRun() {
  if (!state.run) return;
  const run = state.run;
  const models = state.chosen.slice();
  const button = root.querySelector('button[data-export]');
  button.disabled = true;
  try {
    const saliency = root.querySelector('[data-export-saliency]').checked && models.length ? models[0] : null;
    const job = await guarded('starting the export', () => startExport(run, models, saliency));
    if (!job) return;
    const card = jobCard(root.querySelector('[data-export-jobs]'), job, `export ${run}${models.length ? ` with ${models.join(', ')}` : ''}${saliency ? ` and ${saliency}'s saliency` : ''}`);
    const final = await followJob(job.id, card.update);
    if (!announce(final, `exporting ${run}`)) return;
    const recs = await guarded('listing the recordings', refreshRecordings);
    const rec = recs && recs.find((r) => r.name === `${run}.rrd`);
    if (rec) {
      const p = document.createElement('p');
      p.className = 'export-ready';
      p.append('Ready: ', downloadLink(rec), ' — open it with “rerun FILE”.');
      card.element.append(p);
    }
  } finally {
    button.disabled = !state.run;
  }
}

export function initExport(el) {
  root = el;
  const button = root.querySelector('button[data-export]');
  button.addEventListener('click', exportRun);
  subscribe(['run', 'chosen'], () => {
    button.disabled = !state.run;
    root.querySelector('[data-export-what]').textContent = state.run
      ? `${state.run}${state.chosen.length ? `, with the predictions of ${state.chosen.join(', ')}` : ' (no models chosen: ground truth only)'}`
      : 'open a run first';
  });
}
