// The page: wires the views to the shared state and opens the run the address names.
// Each view lives in its own module; this one only starts them and opens runs.

import { getHealth, getJobRules, getLabels, getPalette, getRun, getSignals, onReconnect } from './api.js';
import { guarded, installGlobalHandlers, showError, toast } from './errors.js';
import { defaultChoice, initCompare, refreshModels } from './compare.js';
import { initCounterfactual } from './counterfactual.js';
import { initEvaluate, refreshResults } from './evaluate.js';
import { initExport, refreshRecordings } from './export.js';
import { applyJobRules } from './form-check.js';
import { initHealth } from './health.js';
import { initImport } from './import.js';
import { initLabels } from './labels.js';
import { forgetPaths, initMoment, openMoment } from './moment.js';
import { paletteCss, setPalette } from './modes.js';
import { initPlayback } from './playback.js';
import { initPlots } from './plots.js';
import { initPredictions, reloadPredictions } from './predictions.js';
import { initReviewQueue } from './review-queue.js';
import { initSensitivity } from './sensitivity.js';
import { initRuns, refreshRuns } from './runs.js';
import { initTabs } from './tabs.js';
import { initTimeline } from './timeline.js';
import { initMarkerLanes } from './marker-lanes.js';
import { initPanes } from './panes.js';
import { initTransport } from './transport.js';
import { initTrain } from './train.js';
import { readUrl, installUrlState } from './url-state.js';
import { initViews } from './views.js';
import { clampFrame, notify, state, update } from './state.js';

const $ = (sel) => {
  const el = document.querySelector(sel);
  if (!el) throw new Error(`the page lacks ${sel}`);
  return el;
};

let opening = 0;

function typedSignals(s) {
  return {
    ...s,
    steer: Float32Array.from(s.steer),
    motor: Float32Array.from(s.motor),
    behavioral: Uint8Array.from(s.behavioral),
    recorded_behavioral: Uint8Array.from(s.recorded_behavioral),
    operation: Uint8Array.from(s.operation),
    speed: s.speed ? Float32Array.from(s.speed) : null, // m/s; null: the run records none
  };
}

/** A notice that stays until dismissed: what the page did instead of what the address asked. */
function notice(message) {
  toast(message, { kind: 'notice', title: 'Note', ms: 0 });
}

/** Open a run at a frame: its detail, signals and labels, then the moment view. */
export async function openRun(name, frame = 0) {
  const token = ++opening;
  document.body.dataset.loading = 'run';
  try {
    const [detail, signals, labels] = await Promise.all([getRun(name), getSignals(name), getLabels(name)]);
    if (token !== opening) return;
    update({ playing: false, selection: null });
    state.frames = detail.frames;
    state.frame = Math.max(0, Math.min(detail.frames - 1, frame));
    if (state.frame !== frame) {
      notice(`the address asks for frame ${frame}, but ${name} has frames 0–${detail.frames - 1}: showing frame ${state.frame}`);
    }
    update({ run: name, detail, signals: typedSignals(signals), labels });
    openMoment(name, detail.frames);
    notify('frame');
    $('[data-run-title]').textContent = name;
    $('[data-run-facts]').textContent = runFacts(detail);
    document.title = `${name} · multinet-view`;
    document.body.dataset.run = name;
  } catch (err) {
    showError(err, `opening run ${name}`);
  } finally {
    if (token === opening) delete document.body.dataset.loading;
  }
}

/** The one palette from the server, before anything is drawn (CSS swatches included). */
async function loadPalette() {
  setPalette(await getPalette());
  for (const [name, value] of Object.entries(paletteCss())) document.documentElement.style.setProperty(name, value);
  document.body.dataset.palette = 'server';
}

/** The server's rules that span fields (moments per epoch >= batch size), on both forms. */
async function loadJobRules() {
  applyJobRules(await getJobRules(), {
    train: document.querySelector('form[data-train-form]'),
    experiment: document.querySelector('form[data-experiment]'),
  });
}

function runFacts(d) {
  const auto = d.autonomy === null ? 'expert only' : `autonomy ${d.autonomy.toFixed(1)} %`;
  return `${d.frames} frames · ${d.duration_s.toFixed(1)} s at ${d.frame_rate} Hz · ${d.corrections} corrections · ${auto} · ${d.source || 'unknown source'}`;
}

async function start() {
  installGlobalHandlers();
  initTabs($('#panels'));
  initPanes($('.layout'));
  initRuns($('#runs'), (name) => openRun(name, 0));
  initTimeline($('#timeline'));
  initMarkerLanes($('#timeline'));
  initMoment($('#moment'));
  initCounterfactual($('#moment'));
  initPlots($('#plots'));
  initSensitivity(); // after the plots: it reads their layout
  initPredictions();
  initLabels($('#tab-labels'));
  initCompare($('#tab-compare'));
  initTrain($('#tab-train'));
  initEvaluate($('#tab-evaluate'));
  initExport($('#tab-export'));
  initImport($('#tab-import'));
  initHealth($('#tab-health'), openRun);
  initReviewQueue($('#tab-queue'));
  initViews($('#views'));
  initPlayback($('button[data-play]'));
  initTransport($('#timeline'));
  const wanted = readUrl();
  if (wanted.models.length) update({ chosen: wanted.models });
  onReconnect(() => catchUp(wanted));
  update({ split: wanted.split });
  const [health] = await Promise.all([
    guarded('reaching the server', getHealth),
    guarded('loading the palette', loadPalette),
  ]);
  if (health) $('[data-health]').textContent = `${health.workspace} · v${health.version}`;
  const [runs] = await Promise.all([
    guarded('listing the runs', refreshRuns),
    guarded('listing the models', refreshModels),
    guarded('listing the results', refreshResults),
    guarded('listing the recordings', refreshRecordings),
    guarded('reading the job rules', loadJobRules),
  ]);
  sayUnknownModels(wanted.models);
  if (wanted.ignored.length) notice(`the address's ${wanted.ignored.join(' and ')} was ignored: the default is shown`);
  if (!state.chosen.length) defaultChoice();
  installUrlState();
  const names = (runs || []).filter((r) => !r.error).map((r) => r.name);
  if (wanted.run && !names.includes(wanted.run) && runs) {
    showError(new Error(`the address names run “${wanted.run}”, which this workspace does not have`), 'opening the linked run');
  }
  const name = names.includes(wanted.run) ? wanted.run : names[0];
  if (name) await openRun(name, wanted.run === name ? wanted.frame : 0);
  window.addEventListener('popstate', () => {
    const w = readUrl();
    if (w.run && w.run !== state.run) openRun(w.run, w.frame);
    else if (w.run) update({ frame: clampFrame(w.frame) });
  });
  document.body.dataset.ready = 'true';
}

/** Models the address names that the workspace lacks are said, not dropped without a word. */
function sayUnknownModels(asked) {
  if (!state.models.length) return; // the listing failed: that failure was said already
  const known = new Set(state.models.map((m) => m.name));
  const unknown = asked.filter((m) => !known.has(m));
  if (!unknown.length) return;
  const fallback = state.chosen.length ? 'the others are ticked' : 'the default models are ticked instead';
  notice(`the address names model${unknown.length > 1 ? 's' : ''} ${unknown.map((m) => `“${m}”`).join(', ')}, `
    + `which this workspace does not have: ${fallback}`);
}

/** The server answers again: fetch again what failed while it was away. */
async function catchUp(wanted) {
  if (!state.runs.length) await guarded('listing the runs', refreshRuns);
  // the lists are small: asked again whether or not their request was the one that failed
  guarded('listing the results', refreshResults);
  guarded('listing the recordings', refreshRecordings);
  if (!state.models.length) {
    await guarded('listing the models', refreshModels);
    if (!state.chosen.length) defaultChoice();
  }
  if (!document.querySelector('[data-health]').textContent) {
    const health = await guarded('reaching the server', getHealth);
    if (health) $('[data-health]').textContent = `${health.workspace} · v${health.version}`;
  }
  if (!state.run) {
    const names = state.runs.filter((r) => !r.error).map((r) => r.name);
    const name = names.includes(wanted.run) ? wanted.run : names[0];
    if (name) await openRun(name, wanted.run === name ? wanted.frame : 0);
    return;
  }
  reloadPredictions(); // cached by the server: quick; and Compare asks for its scores again
  forgetPaths();
}

start();
