// The Health tab: the server's dataset health report (multinet/health.py), per mode and per run,
// each finding a link to its frames: a click opens the run there and selects the range, so a
// person sees it on the timeline and can relabel it in the Labels tab. Nothing is computed here.

import { getHealthReport } from './api.js';
import { guarded } from './errors.js';
import { state, seek, subscribe, update } from './state.js';

let root;
let openAt = async () => {};
let loading = 0;

const el = (tag, props = {}, ...children) => {
  const node = Object.assign(document.createElement(tag), props);
  node.append(...children);
  return node;
};

const KIND_WORDS = {
  still: 'still', jerk: 'jerky', gap: 'dropped frames', flicker: 'label flicker',
  lead: 'lead car', speed: 'speed unlike its mode',
};

/** The address of a finding's first frame, as url-state.js writes it (a link one can share). */
const hrefOf = (run, frame) => `?${new URLSearchParams({ run, frame: String(frame) })}`;

async function jumpTo(run, finding) {
  if (state.run !== run) await openAt(run, finding.start);
  else seek(finding.start);
  if (state.run === run) update({ selection: { start: finding.start, stop: finding.stop } });
}

function findingItem(run, f) {
  const link = el('a', { href: hrefOf(run, f.start), className: 'finding-link' },
    `${KIND_WORDS[f.kind] || f.kind} · frames ${f.start}–${f.stop - 1} (${f.mode})`);
  link.dataset.finding = f.kind;
  link.dataset.findingRun = run;
  link.dataset.start = String(f.start);
  link.dataset.stop = String(f.stop);
  link.title = f.message;
  link.addEventListener('click', (ev) => {
    ev.preventDefault();
    guarded('jumping to the finding', () => jumpTo(run, f));
  });
  return el('li', {}, link, el('span', { className: 'finding-message' }, f.message));
}

function modesTable(modes) {
  const head = el('tr', {}, ...['mode', 'time', 'usable moments', 'corrected', 'findings']
    .map((t) => el('th', {}, t)));
  const rows = modes.map((m) => el('tr', {},
    el('td', {}, m.mode), el('td', {}, `${m.seconds.toFixed(1)} s`),
    el('td', {}, String(m.usable_moments)), el('td', {}, `${m.correction_seconds.toFixed(1)} s`),
    el('td', {}, String(m.findings))));
  return el('table', { className: 'health-modes' }, head, ...rows);
}

function runBlock(r) {
  const facts = `${r.seconds.toFixed(1)} s · ${r.usable_moments} usable moments · `
    + `${r.corrections_per_minute.toFixed(1)} corrections/min`;
  const block = el('details', { className: 'health-run' },
    el('summary', {}, el('strong', {}, r.run), ' ',
      el('span', { className: 'muted' }, `${r.findings.length} finding${r.findings.length === 1 ? '' : 's'} · ${facts}`)),
    el('ul', { className: 'findings' }, ...r.findings.map((f) => findingItem(r.run, f))));
  block.dataset.healthRun = r.run;
  block.open = r.findings.length > 0 && r.findings.length <= 20;
  return block;
}

function render(report) {
  const counts = Object.entries(report.counts);
  const summary = counts.length
    ? counts.map(([k, n]) => `${n} ${KIND_WORDS[k] || k}`).join(' · ')
    : 'no findings: every run looks clean';
  const withFindings = report.runs.filter((r) => r.findings.length);
  const clean = report.runs.length - withFindings.length;
  root.querySelector('[data-health-summary]').textContent = summary;
  root.querySelector('[data-health-modes]').replaceChildren(modesTable(report.modes));
  const list = root.querySelector('[data-health-runs]');
  list.replaceChildren(
    ...withFindings.map(runBlock),
    ...report.unreadable.map((u) => el('p', { className: 'error-text' }, `${u.run}: ${u.error}`)),
    el('p', { className: 'muted' }, `${clean} run${clean === 1 ? '' : 's'} without findings.`),
  );
}

/** Ask the server for the report (cached there per run and labels digest) and show it. */
export async function refreshHealth() {
  const token = ++loading;
  root.dataset.loaded = 'false';
  root.querySelector('[data-health-summary]').textContent = 'reading every run…';
  const report = await guarded('reading the health report', getHealthReport);
  if (token !== loading || !report) return;
  render(report);
  root.dataset.loaded = 'true';
}

/** `open(run, frame)` opens a run at a frame (app.js's openRun). */
export function initHealth(section, open) {
  root = section;
  openAt = open;
  root.querySelector('[data-health-refresh]').addEventListener('click', () => refreshHealth());
  const visible = () => !root.hidden;
  // shown: read it; a label edit while shown: read it again (the server recomputes one run)
  new MutationObserver(() => { if (visible()) refreshHealth(); })
    .observe(root, { attributes: true, attributeFilter: ['hidden'] });
  let seen = '';
  subscribe('labels', (labels) => {
    const now = `${state.run}@${labels ? labels.version : ''}`;
    const edited = seen.startsWith(`${state.run}@`) && seen !== now; // same run, new version
    seen = now;
    if (edited && visible() && root.dataset.loaded === 'true') refreshHealth();
  });
}
