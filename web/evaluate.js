// Evaluating: start the paper's experiment (MultiNet against one MTL network per mode over seeded
// trials), a validation of saved models or a closed-loop drive, follow it, and read the results
// as the paper shows them: validation loss per mode with 95% confidence intervals, ΔLoss %,
// curves over epochs, autonomy % per mode (Table 3), loss against autonomy. Every number is the
// server's; the drives behind an autonomy figure open as runs.

import { getResultText, jobLog, listResults, resultUrl, startJob } from './api.js';
import { guarded, showError } from './errors.js';
import { checkForm, watchForm } from './form-check.js';
import { announce, followJob, jobCard } from './jobs.js';
import { lineChart } from './charts.js';
import { modeColor } from './modes.js';
import { state } from './state.js';
import { queryFor } from './url-state.js';
import { refreshRuns } from './runs.js';

const KIND_COLORS = { multinet: '#3f7fe0', mtl: '#e5484d', branched: '#2fa36b' };
const KIND_NAMES = { multinet: 'MultiNet', mtl: 'MTL', branched: 'Branched' };
let root;
const EVALUATION = 'evaluation';
// columns of evaluation.csv that identify rather than score: kept in the row's title (hover), so
// the per-mode losses fit the panel at 1280 px
const IDENTITY_COLUMNS = new Set(['split_fingerprint', 'kind', 'epoch']);

export class EvaluateError extends Error {
  constructor(message) {
    super(message);
    this.name = 'EvaluateError';
  }
}

const fmt = (v) => (v === null || v === undefined || !Number.isFinite(v) ? '–' : v.toFixed(5));
const ci = (t) => (Array.isArray(t) ? `${fmt(t[0])} [${fmt(t[1])}, ${fmt(t[2])}]` : '–');

function cellRow(cells, tag = 'td') {
  const tr = document.createElement('tr');
  for (const c of cells) {
    const td = document.createElement(tag);
    if (c instanceof Node) td.append(c);
    else td.textContent = c;
    tr.append(td);
  }
  return tr;
}

function modeCell(mode) {
  const span = document.createElement('span');
  const sw = document.createElement('i');
  sw.className = 'swatch';
  sw.style.background = mode === 'all' || mode === 'overall' ? '#555' : modeColor(mode);
  span.append(sw, mode);
  return span;
}

/** The paper's table: per mode, MultiNet and the baseline (mean [95% CI]) and ΔLoss %. */
function deltaTable(summary) {
  const wrap = document.createElement('div');
  for (const [base, perMode] of Object.entries(summary.delta || {})) {
    const table = document.createElement('table');
    table.className = 'results-table';
    table.dataset.resultTable = base;
    const caption = document.createElement('caption');
    const trials = summary.config ? summary.config.trials : '?';
    caption.textContent = `Validation loss after ${summary.epochs} epochs, mean [95% CI] over ${trials} trials`;
    table.append(caption);
    const thead = document.createElement('thead');
    thead.append(cellRow(['mode', 'MultiNet', KIND_NAMES[base] || base, 'ΔLoss %', 'CIs overlap'], 'th'));
    const tbody = document.createElement('tbody');
    for (const [mode, d] of Object.entries(perMode)) {
      const tr = cellRow([modeCell(mode), ci(d.multinet), ci(d.baseline),
        Number.isFinite(d.delta_loss_percent) ? d.delta_loss_percent.toFixed(1) : '–', d.intervals_overlap ? 'yes' : 'no']);
      if (d.multinet_lower) tr.classList.add('multinet-better');
      tbody.append(tr);
    }
    table.append(thead, tbody);
    wrap.append(table);
  }
  return wrap;
}

function curvePlots(summary) {
  const box = document.createElement('div');
  box.className = 'result-plots';
  for (const mode of summary.modes || []) {
    const series = Object.entries(summary.curves || {}).map(([kind, perMode]) => {
      const c = perMode[mode];
      return {
        name: KIND_NAMES[kind] || kind,
        color: KIND_COLORS[kind] || '#555',
        points: c.mean.map((v, e) => [e + 1, v]),
        band: c.mean.map((_, e) => [e + 1, c.low[e], c.high[e]]),
      };
    });
    box.append(lineChart(series, { title: mode === 'all' || mode === 'overall' ? 'all modes' : `${mode} mode`, xLabel: 'epoch', yLabel: 'val loss', width: 300, height: 170 }));
  }
  return box;
}

/** A value as the table shows it: an empty loss as – (the split had no moments of that mode,
 * as Compare says it), a loss to 4 decimals, a ratio to the constant to 2. */
function cellText(c, head) {
  if (c === '') return '–';
  if (RATIO.test(head) && Number.isFinite(Number(c))) return Number(c).toFixed(2);
  return /^-?\d*\.\d{5,}/.test(c) ? Number(c).toFixed(4) : c;
}

const RATIO = /^(.+)_ratio$/; // evaluate's `<mode>_ratio`: the mode's loss / its constant

/** One table of some of a CSV's columns (`cols`: indices), mode names with their swatch. */
function columnsTable(rows, cols, hidden, name, headOf = (h) => h) {
  const modes = new Set(['direct', 'follow', 'furtive', 'overall', 'all', ...(state.signals ? state.signals.behavioral_names : [])]);
  const table = document.createElement('table');
  table.className = 'results-table compact';
  table.dataset.resultTable = name;
  const thead = document.createElement('thead');
  thead.append(cellRow(cols.map((i) => {
    const h = headOf(rows[0][i]);
    return modes.has(h) ? modeCell(h) : h;
  }), 'th'));
  const tbody = document.createElement('tbody');
  for (const r of rows.slice(1, 200)) {
    const tr = cellRow(cols.map((i) => cellText(r[i], rows[0][i])));
    tr.title = hidden.map((i) => `${rows[0][i]}: ${r[i]}`).join('\n');
    tbody.append(tr);
  }
  table.append(thead, tbody);
  const box = document.createElement('div');
  box.className = 'table-scroll';
  box.append(table);
  return box;
}

/**
 * A result's CSV as tables that fit the panel: per-mode columns first-class, columns that only
 * identify (the split's fingerprint) moved into each row's title; evaluate's ratios to each
 * mode's constant in a second table of their own, so three modes still fit.
 */
function csvTable(text, name) {
  const rows = text.trim().split('\n').map((l) => l.split(','));
  const head = rows[0];
  const hidden = head.map((h, i) => (IDENTITY_COLUMNS.has(h) ? i : -1)).filter((i) => i >= 0);
  const ratios = head.map((h, i) => (RATIO.test(h) ? i : -1)).filter((i) => i >= 0);
  const keep = head.map((h, i) => (IDENTITY_COLUMNS.has(h) || RATIO.test(h) ? -1 : i)).filter((i) => i >= 0);
  const main = columnsTable(rows, keep, hidden, name);
  if (!ratios.length) return main;
  const box = document.createElement('div');
  const caption = document.createElement('p');
  caption.className = 'hint';
  caption.textContent = "each mode's loss ÷ that mode's constant (its training-split mean): below 1 is learning, 0.5 or less the sample models' aim";
  box.append(main, caption, columnsTable(rows, [keep[0], ...ratios], hidden, `${name}#ratio`, (h) => h.replace(RATIO, '$1')));
  return box;
}

const pct = (v) => (Number.isFinite(v) ? v.toFixed(1) : '–');
const pctCi = (t) => (Array.isArray(t) ? (Number.isFinite(t[1]) ? `${pct(t[0])} [${pct(t[1])}, ${pct(t[2])}]` : pct(t[0])) : '–');

/** A link that opens a drive as a run (the page's own address, so Back returns here). */
function runLink(run, text, frame = 0) {
  const a = document.createElement('a');
  a.href = queryFor({ run, frame });
  a.textContent = text;
  a.dataset.openRun = run;
  a.addEventListener('click', (e) => {
    e.preventDefault();
    guarded('opening the drive', async () => {
      const known = () => state.runs.some((r) => r.name === run);
      if (!known()) await refreshRuns(); // a drive just made
      if (!known()) throw new EvaluateError(`the drive ${run} is not in this workspace (a result copied without its drives, e.g. the shipped sample's): run the evaluation here to drive it again`);
      window.history.pushState(null, '', a.href);
      window.dispatchEvent(new PopStateEvent('popstate'));
    });
  });
  return a;
}

/** A number and, beneath it, the drives behind it: each route's autonomy, each a run. */
function driveCell(text, drives) {
  const box = document.createElement('div');
  const value = document.createElement('span');
  value.className = 'autonomy-value';
  value.textContent = text;
  const list = document.createElement('span');
  list.className = 'drive-links';
  for (const d of drives) {
    const first = d.takeovers && d.takeovers.length ? d.takeovers[0].frame : 0;
    const link = runLink(d.run, `${d.route} ${pct(d.autonomy)}`, first);
    link.title = `${d.world || ''}${d.takeovers && d.takeovers.length ? `; takeovers: ${d.takeovers.map((x) => x.reason).join(', ')}` : '; never taken over'}`;
    list.append(link, ' ');
  }
  box.append(value, list);
  return box;
}

/** `evaluate --drive`'s result: autonomy % per model and mode (mean [95% CI] over routes). */
function autonomyTable(doc) {
  const modes = [...new Set(doc.summary.map((r) => r.mode))];
  const models = [...new Set(doc.summary.map((r) => r.model))];
  const table = document.createElement('table');
  table.className = 'results-table';
  table.dataset.autonomyTable = doc.name;
  const caption = document.createElement('caption');
  const routes = doc.routes ? `${doc.routes.label}, fingerprint ${doc.routes.fingerprint}` : 'routes';
  caption.textContent = `Autonomy %, mean [95% CI] over routes (${routes})`;
  const thead = document.createElement('thead');
  thead.append(cellRow(['model', ...modes.map(modeCell)], 'th'));
  const tbody = document.createElement('tbody');
  for (const model of models) {
    const cells = modes.map((mode) => {
      const row = doc.summary.find((r) => r.model === model && r.mode === mode);
      if (!row) return '–';
      const drives = doc.drives.filter((d) => d.model === model && d.mode === mode);
      return driveCell(pctCi([row.mean, row.low, row.high]), drives);
    });
    const tr = cellRow([model, ...cells]);
    tr.dataset.model = model;
    tbody.append(tr);
  }
  table.append(caption, thead, tbody);
  return table;
}

/** The paper's Table 3 from an experiment: autonomy per kind and mode over trials, drives below. */
function experimentAutonomy(summary) {
  const modes = Object.keys(Object.values(summary.autonomy)[0] || {});
  const table = document.createElement('table');
  table.className = 'results-table';
  table.dataset.resultTable = 'autonomy';
  const caption = document.createElement('caption');
  caption.textContent = `Autonomy %, mean [95% CI] over ${summary.config.trials} trials, on ${summary.route_set.label} (fingerprint ${summary.route_set.fingerprint})`;
  const thead = document.createElement('thead');
  thead.append(cellRow(['driver', ...modes.map(modeCell)], 'th'));
  const tbody = document.createElement('tbody');
  const drivesOf = (pred, mode) => Object.values(summary.models).filter(pred).flatMap((m) => m.drives[mode] || []);
  for (const [kind, perMode] of Object.entries(summary.autonomy)) {
    tbody.append(cellRow([KIND_NAMES[kind] || kind, ...modes.map((m) => driveCell(pctCi(perMode[m]), drivesOf((x) => x.kind === kind, m)))]));
  }
  for (const ref of summary.references || []) {
    const m = summary.models[ref];
    if (m) tbody.append(cellRow([`${ref} (over routes)`, ...modes.map((mode) => driveCell(pctCi(m.autonomy[mode]), m.drives[mode] || []))]));
  }
  table.append(caption, thead, tbody);
  return table;
}

function correlationTable(summary) {
  const table = document.createElement('table');
  table.className = 'results-table';
  table.dataset.resultTable = 'correlation';
  const caption = document.createElement('caption');
  caption.textContent = 'Validation loss against autonomy over all trained models: Pearson r [95% CI]';
  const thead = document.createElement('thead');
  thead.append(cellRow(['mode', 'r', 'models'], 'th'));
  const tbody = document.createElement('tbody');
  for (const [mode, c] of Object.entries(summary.correlation)) {
    const r = Number.isFinite(c.r) ? (Number.isFinite(c.low) ? `${c.r.toFixed(2)} [${c.low.toFixed(2)}, ${c.high.toFixed(2)}]` : c.r.toFixed(2)) : '–';
    tbody.append(cellRow([modeCell(mode), r, String(c.n)]));
  }
  table.append(caption, thead, tbody);
  return table;
}

function scatterImage(result, names) {
  const box = document.createElement('div');
  if (!names.includes('scatter.png')) return box;
  const img = document.createElement('img');
  img.alt = 'validation loss against autonomy, per mode';
  img.src = resultUrl(result.name, 'scatter.png');
  img.className = 'result-png';
  img.dataset.scatter = result.name;
  box.append(img);
  return box;
}

let showing = 0; // the latest showResult call: an older one that finishes later is dropped

async function showResult(result, target) {
  const mine = ++showing;
  const box = document.createDocumentFragment(); // filled off-screen, shown at once when complete
  const names = result.files.map((f) => f.name);
  const head = document.createElement('h4');
  head.textContent = result.name;
  box.append(head);
  if (names.includes('experiment.json')) {
    const summary = JSON.parse(await getResultText(result.name, 'experiment.json'));
    box.append(deltaTable(summary), curvePlots(summary));
    if (summary.autonomy) box.append(experimentAutonomy(summary), correlationTable(summary), scatterImage(result, names));
  } else if (names.includes('autonomy.json')) {
    box.append(autonomyTable(JSON.parse(await getResultText(result.name, 'autonomy.json'))));
  } else {
    for (const f of result.files.filter((x) => x.name.endsWith('.csv')).slice(0, 3)) {
      box.append(csvTable(await getResultText(result.name, f.name), f.name));
    }
  }
  const pngs = result.files.filter((f) => f.name.endsWith('.png'));
  if (pngs.length) {
    const details = document.createElement('details');
    const s = document.createElement('summary');
    s.textContent = `plots as files (${pngs.length})`;
    details.append(s);
    for (const f of pngs) {
      const img = document.createElement('img');
      img.loading = 'lazy';
      img.alt = f.name;
      img.src = resultUrl(result.name, f.name);
      img.className = 'result-png';
      details.append(img);
    }
    box.append(details);
  }
  const links = document.createElement('p');
  links.className = 'result-files';
  links.append('files: ');
  for (const f of result.files) {
    const a = document.createElement('a');
    a.href = resultUrl(result.name, f.name);
    a.target = '_blank';
    a.rel = 'noopener';
    a.textContent = f.name;
    links.append(a, ' ');
  }
  box.append(links);
  if (mine !== showing) return;
  target.replaceChildren(box);
  target.dataset.result = result.name;
}

export async function refreshResults() {
  const results = await listResults();
  const select = root.querySelector('select[data-results]');
  const keep = select.value;
  select.replaceChildren(...results.map((r) => new Option(`${r.name} (${r.files.length} files)`, r.name)));
  if (!results.length) select.append(new Option('no results yet', ''));
  if (keep && results.some((r) => r.name === keep)) select.value = keep;
  else { // first open: an experiment's card (sample_data/results ships one) before the rest
    const exp = results.find((r) => r.files.some((f) => f.name === 'experiment.json'));
    if (exp) select.value = exp.name;
  }
  select.onchange = () => {
    const r = results.find((x) => x.name === select.value);
    if (r) guarded('showing the result', () => showResult(r, root.querySelector('[data-result-view]')));
  };
  if (select.value) select.onchange();
  return results;
}

function experimentParams(form) {
  const problems = checkForm(form); // each said beside its field (trials >= 2: a CI needs two)
  if (problems.length) throw new EvaluateError(problems.map((p) => p.problem).join('; '));
  const data = new FormData(form);
  const trials = Number.parseInt(data.get('trials'), 10);
  const epochs = Number.parseInt(data.get('epochs'), 10);
  const name = String(data.get('name') || '').trim() || 'experiment';
  const preset = String(data.get('preset') || '');
  if (preset) return { preset, name }; // the preset's trials, epochs and route set (the CLI's)
  const params = { trials, epochs, name };
  const mpe = Number.parseInt(data.get('moments_per_epoch'), 10);
  if (mpe > 0) params.moments_per_epoch = mpe;
  return params;
}

async function run(kind, params, title, after) {
  const job = await guarded(`starting ${title}`, () => startJob(kind, params));
  if (!job) return;
  const card = jobCard(root.querySelector('[data-eval-jobs]'), job, title);
  const final = await followJob(job.id, card.update);
  if (announce(final, title)) await after(final, card);
}

function startExperiment(e) {
  e.preventDefault();
  let params;
  try { params = experimentParams(e.target); } catch (err) { showError(err, 'starting the experiment'); return; }
  run('experiment', params, `experiment ${params.name}`, () => showLatest(params.name));
}

/** A job wrote results/NAME: list the results again and show that one. */
async function showLatest(name) {
  const results = await guarded('listing the results', refreshResults);
  const select = root.querySelector('select[data-results]');
  if (!results || !results.some((r) => r.name === name)) return;
  select.value = name;
  select.onchange();
}

function startEvaluation(e) {
  e.preventDefault();
  const models = state.chosen.length ? state.chosen : undefined;
  run('evaluate', models ? { models } : {}, `validation of ${models ? models.join(', ') : 'all models'}`, async (job, card) => {
    const log = await guarded('reading the evaluation', () => jobLog(job.id));
    if (!log) return;
    const pre = document.createElement('pre');
    pre.className = 'eval-table';
    pre.dataset.evaluation = job.id;
    pre.textContent = log.split('\n').filter((l) => !l.startsWith('$ ') && !/it\/s|s\/it/.test(l)).join('\n').trim();
    card.element.append(pre);
    await showLatest(EVALUATION); // `evaluate` writes results/evaluation/
  });
}

function closedLoopParams(form) {
  const problems = checkForm(form);
  if (problems.length) throw new EvaluateError(problems.map((p) => p.problem).join('; '));
  const data = new FormData(form);
  const modes = data.getAll('mode');
  if (!modes.length) throw new EvaluateError('tick at least one mode to drive');
  const name = String(data.get('name') || '').trim() || 'closed-loop';
  const params = { drive: true, modes: modes.join(','), name, force: true };
  const routeSet = String(data.get('route_set') || '');
  if (routeSet) params.route_set = routeSet;
  else {
    params.routes = Number.parseInt(data.get('routes'), 10);
    params.distance = Number.parseFloat(data.get('distance'));
  }
  const refs = data.getAll('reference');
  if (refs.length) params.references = refs.join(',');
  if (state.chosen.length) params.models = state.chosen;
  return params;
}

function startClosedLoop(e) {
  e.preventDefault();
  let params;
  try { params = closedLoopParams(e.target); } catch (err) { showError(err, 'starting the closed loop'); return; }
  const who = params.models ? params.models.join(', ') : 'all models';
  run('evaluate', params, `closed loop ${params.name} (${who})`, async (job, card) => {
    const doc = await guarded('reading the autonomy table', async () => JSON.parse(await getResultText(params.name, 'autonomy.json')));
    if (!doc) return;
    const table = autonomyTable(doc);
    table.dataset.job = job.id;
    card.element.append(table);
    await showLatest(params.name);
  });
}

export function initEvaluate(el) {
  root = el;
  root.querySelector('form[data-experiment]').addEventListener('submit', startExperiment);
  watchForm(root.querySelector('form[data-experiment]'));
  root.querySelector('form[data-evaluation]').addEventListener('submit', startEvaluation);
  root.querySelector('form[data-closed-loop]').addEventListener('submit', startClosedLoop);
  watchForm(root.querySelector('form[data-closed-loop]'));
  root.querySelector('button[data-refresh-results]').addEventListener('click', () => guarded('listing the results', refreshResults));
}
