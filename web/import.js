// Import: a tub, bag, .mcap file or LeRobot dataset under the user's home, named in a path box
// that completes from the server (GET /import/browse); "Show the mapping" prints what
// `import --list` prints (GET /import/preview) and offers each role of the map to change, with
// the signals' ranges; Import runs `multinet-view import` as a job, and the run appears in the
// run list when it is done. The server checks every path (home only, links resolved).

import { browseImport, previewImport, startJob } from './api.js';
import { guarded } from './errors.js';
import { announce, followJob, jobCard } from './jobs.js';
import { refreshRuns } from './runs.js';

let root;
let preview = null; // the last preview: { source, path, map, lines }

// The flag each role of a preview's map takes (lerobot's operation column is --intervention).
const FLAGS = {
  rosbag: { left: 'left', right: 'right', steer: 'steer', motor: 'motor', behavioral: 'behavioral', operation: 'operation' },
  lerobot: { steer: 'steer', motor: 'motor', left: 'left', right: 'right', operation: 'intervention' },
  donkeycar: {},
};
const EXTRA = {
  rosbag: [['steer_range', 'steer range LO,HI'], ['motor_range', 'motor range LO,HI']],
  lerobot: [['steer_range', 'steer range LO,HI'], ['motor_range', 'motor range LO,HI'], ['episodes', 'episodes, e.g. 0,2-5']],
  donkeycar: [],
};

const $ = (sel) => root.querySelector(sel);

let completing = 0;
async function complete() {
  const ticket = ++completing;
  const listing = await browseImport($('[data-import-path]').value).catch(() => null);
  if (!listing || ticket !== completing) return;
  $('[data-import-completions]').replaceChildren(...listing.entries.map((e) => {
    const o = document.createElement('option');
    o.value = e.path;
    o.label = e.source ? `${e.name} — ${e.source}` : e.name;
    return o;
  }));
}

function field(name, label, value, placeholder = '') {
  const l = document.createElement('label');
  l.textContent = `${label} `;
  const input = document.createElement('input');
  input.type = 'text';
  input.name = name;
  input.value = value;
  input.placeholder = placeholder;
  input.dataset.original = value;
  input.spellcheck = false;
  l.append(input);
  return l;
}

async function showMapping() {
  const path = $('[data-import-path]').value.trim();
  $('button[data-import]').disabled = true;
  const p = await guarded('reading the source', () => previewImport(path));
  if (!p) return;
  preview = p;
  const lines = $('[data-import-lines]');
  lines.hidden = false;
  lines.textContent = p.lines.join('\n');
  const form = $('[data-import-map]');
  const flags = FLAGS[p.source];
  form.replaceChildren(
    ...Object.entries(flags).map(([role, flag]) => field(flag, role, p.map[role] || '', 'as found')),
    ...EXTRA[p.source].map(([name, label]) => field(name, label, '', 'as found')),
    field('name', 'run name', '', 'the source\'s name'),
  );
  form.hidden = false;
  form.dataset.source = p.source;
  $('button[data-import]').disabled = false;
}

function params() {
  const out = { source: preview.source, path: preview.path };
  for (const input of $('[data-import-map]').querySelectorAll('input')) {
    const v = input.value.trim();
    if (v && v !== input.dataset.original) out[input.name] = v; // unchanged: the import finds it
  }
  return out;
}

async function runImport() {
  if (!preview) return;
  const button = $('button[data-import]');
  button.disabled = true;
  try {
    const job = await guarded('starting the import', () => startJob('import', params()));
    if (!job) return;
    const card = jobCard($('[data-import-jobs]'), job, `import ${preview.path}`);
    const final = await followJob(job.id, card.update);
    if (announce(final, `importing ${preview.path}`)) await guarded('listing the runs', refreshRuns);
  } finally {
    button.disabled = false;
  }
}

export function initImport(el) {
  root = el;
  const path = $('[data-import-path]');
  path.addEventListener('input', () => {
    preview = null;
    $('button[data-import]').disabled = true;
    complete();
  });
  path.addEventListener('keydown', (e) => { if (e.key === 'Enter') showMapping(); });
  $('[data-import-preview]').addEventListener('click', showMapping);
  $('button[data-import]').addEventListener('click', runImport);
  complete();
}
