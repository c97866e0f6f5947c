// Export: the open run as a Rerun recording (.rrd, with the compared models' predictions), an
// MCAP file (with them too), a DonkeyCar tub or a LeRobot dataset, each made by a server job and
// then downloaded (a folder as a .zip). What is already in the workspace is listed too.

import {
  exportUrl, listExports, listRecordings, recordingUrl, startExport, startFormatExport,
} from './api.js';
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

const FORMAT_CARRIES_MODELS = new Set(['rrd', 'mcap']);
const format = () => root.querySelector('[data-export-format]').value;

function exportLink(e) {
  const a = document.createElement('a');
  a.href = exportUrl(e.name);
  a.download = e.folder ? `${e.name}.zip` : e.name;
  a.textContent = `${e.name}${e.folder ? '.zip' : ''} (${fmtSize(e.size)})`;
  a.dataset.exportFile = e.name;
  return a;
}

export async function refreshExports() {
  const list = await listExports();
  const ul = root.querySelector('[data-exports]');
  ul.replaceChildren(...list.map((e) => {
    const li = document.createElement('li');
    li.append(exportLink(e), ` · ${e.modified.replace('T', ' ').slice(0, 19)}`);
    return li;
  }));
  if (!list.length) ul.textContent = 'none yet';
  return list;
}

async function exportFormat(run, fmt) {
  const models = FORMAT_CARRIES_MODELS.has(fmt) ? state.chosen.slice() : [];
  const body = { run, format: fmt, models };
  if (fmt === 'lerobot') body.codec = root.querySelector('[data-export-codec]').value;
  const job = await guarded(`starting the ${fmt} export`, () => startFormatExport(body));
  if (!job) return;
  const card = jobCard(root.querySelector('[data-export-jobs]'), job, `export ${run} as ${fmt}${models.length ? ` with ${models.join(', ')}` : ''}`);
  const final = await followJob(job.id, card.update);
  if (!announce(final, `exporting ${run} as ${fmt}`)) return;
  const name = job.params.out.split('/').pop();
  const list = await guarded('listing the exports', refreshExports);
  const done = list && list.find((e) => e.name === name);
  if (done) {
    const p = document.createElement('p');
    p.className = 'export-ready';
    p.append('Ready: ', exportLink(done));
    card.element.append(p);
  }
}

async function exportRun() {
  if (!state.run) return;
  const run = state.run;
  if (format() !== 'rrd') {
    const button = root.querySelector('button[data-export]');
    button.disabled = true;
    try {
      await exportFormat(run, format());
    } finally {
      button.disabled = !state.run;
    }
    return;
  }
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

function showFormat() {
  const fmt = format();
  for (const el of root.querySelectorAll('[data-export-option]')) el.hidden = el.dataset.exportOption !== fmt;
  root.querySelector('button[data-export]').textContent = {
    rrd: 'Export .rrd', mcap: 'Export .mcap', donkeycar: 'Export tub', lerobot: 'Export dataset',
  }[fmt];
}

export function initExport(el) {
  root = el;
  const button = root.querySelector('button[data-export]');
  button.addEventListener('click', exportRun);
  root.querySelector('[data-export-format]').addEventListener('change', showFormat);
  root.querySelector('[data-refresh-exports]').addEventListener('click', () => guarded('listing the exports', refreshExports));
  guarded('listing the exports', refreshExports);
  subscribe(['run', 'chosen'], () => {
    button.disabled = !state.run;
    root.querySelector('[data-export-what]').textContent = state.run
      ? `${state.run}${state.chosen.length ? `, with the predictions of ${state.chosen.join(', ')}` : ' (no models chosen: ground truth only)'}`
      : 'open a run first';
  });
}
