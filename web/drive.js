// The Drive tab: a model drives the simulated world live (30 Hz on the server) and you take
// over by holding Space (or any gamepad button); the arrow keys steer and speed up while you
// hold it. The page shows the camera with the predicted path, who drives, autonomy % and the
// correction count; the drive is written as a run, and one click merges its corrections into
// the training set and retrains (DAgger). Protocol: docs/LIVE_DRIVE.md.
//
// This module builds its own tab (button and panel) before app.js wires the tabs, so the
// rest of the page needs only its <script> line. While a drive runs, the centre of the page
// shows it large (web/live-view.js).

import { API, getJson, listModels, postJson } from './api.js';
import { refreshModels } from './compare.js';
import { guarded, showError, toast } from './errors.js';
import { announce, followJob, jobCard } from './jobs.js';
import { operationColor } from './modes.js';
import { refreshRuns } from './runs.js';
import { subscribe } from './state.js';
import { drawTrainingCurves, trainingHistory } from './train.js';
import { drawCamera, drawLiveFrame, hideLiveView, showLiveView } from './live-view.js';
import { addGaugeFields, drawGauge, fillGaugeModels, gaugeBody, gaugeResult, gaugeStatus, gaugeView } from './drive-gauge.js';

const MODES = ['direct', 'follow', 'furtive'];
const CONDITIONS = ['day', 'evening', 'night', 'day-wet', 'evening-wet', 'night-wet', 'day-mud'];
const INPUT_MS = 50; // how often the input loop looks at the keys and the gamepad
const HEARTBEAT_MS = 200; // the server ends a drive whose steering tab is silent for 3 s
const STEER_KEY = 0.35; // how far an arrow key turns the wheel from straight
const CRUISE = 0.62; // motor while you hold the takeover (about 2 m/s); Up adds, Down stops
const TOKEN_KEY = 'multinet-drive-token';

export class DriveError extends Error {
  constructor(message) {
    super(message);
    this.name = 'DriveError';
  }
}

const drive = {
  root: null, ws: null, role: 'none', token: null, name: null, model: null, seq: 0,
  keys: new Set(), lastSent: 0, lastInput: '', pressAt: null, lastTick: null, bitmap: null,
};

function el(tag, attrs = {}, ...children) {
  const node = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (k === 'text') node.textContent = v;
    else if (k.startsWith('data-') || k === 'role' || k === 'for' || k === 'title') node.setAttribute(k, v);
    else node[k] = v;
  }
  node.append(...children);
  return node;
}

const options = (values, chosen) => values.map((v) => el('option', { value: v, text: v, selected: v === chosen }));
const $ = (sel) => drive.root.querySelector(sel);

function buildPanel(panels) {
  const nav = panels.querySelector('nav.tabs');
  nav.append(el('button', { type: 'button', role: 'tab', 'data-tab': 'drive', text: 'Drive' }));
  const form = el('form', { className: 'form', 'data-drive-form': '' },
    el('label', { text: 'Model ' }, el('select', { name: 'model', 'data-drive-model': '' })),
    el('label', { text: 'Behavioral mode ' }, el('select', { name: 'mode' }, ...options(MODES, 'direct'))),
    el('label', { text: 'World ' }, el('input', { name: 'world_seed', type: 'number', min: 0, value: 0 })),
    el('label', { text: 'Condition ' }, el('select', { name: 'condition' }, ...options(CONDITIONS, 'day'))),
    el('label', { className: 'inline', text: ' simulated safety driver' },
      el('input', { name: 'safety', type: 'checkbox', checked: true })),
    el('button', { type: 'submit', className: 'primary', 'data-drive-start': '', text: 'Start driving' }));
  form.querySelector('label.inline').prepend(form.querySelector('[name=safety]'));
  addGaugeFields(form);
  const facts = el('div', { className: 'row drive-facts' },
    el('strong', { 'data-drive-operation': '', text: '—' }),
    el('span', { text: 'autonomy ' }, el('b', { 'data-drive-autonomy': '', text: '—' })),
    el('span', { text: 'corrections ' }, el('b', { 'data-drive-corrections': '', text: '0' })),
    el('span', { className: 'muted', 'data-drive-rate': '' }),
    el('span', { className: 'muted', 'data-drive-latency': '' }));
  const canvas = el('canvas', { width: 336, height: 188, 'data-drive-camera': '' });
  canvas.style.width = '100%';
  canvas.style.border = '3px solid #888';
  canvas.style.borderRadius = '4px';
  const modes = el('div', { className: 'mode-buttons', 'data-drive-modes': '' },
    ...MODES.map((m, i) => el('button', { type: 'button', 'data-drive-mode': m, text: `${i + 1} ${m}` })));
  const live = el('div', { 'data-drive-live': '', hidden: true }, facts, gaugeView(), canvas, modes,
    el('div', { className: 'row' },
      el('button', { type: 'button', 'data-drive-stop': '', text: 'Stop and save the run' }),
      el('span', { className: 'muted', 'data-drive-role': '' })),
    el('p', { className: 'hint', 'data-drive-hint': '' }),
    el('details', { 'data-drive-views': '' }, el('summary', { text: 'Live Rerun and viser views' }),
      el('div', { className: 'views', 'data-drive-view-frames': '' })));
  const retrain = el('form', { className: 'form', 'data-drive-retrain': '' },
    el('h3', { text: 'DAgger: merge the corrections, retrain' }),
    el('p', { className: 'hint', 'data-drive-corrections-ready': '', text: 'No live drive with corrections yet.' }),
    el('label', { text: 'Model that drove ' }, el('select', { name: 'model', 'data-drive-retrain-model': '' })),
    el('fieldset', {}, el('legend', { text: 'Start from' }),
      el('label', { className: 'inline' }, el('input', { type: 'radio', name: 'start', value: 'fine-tune', checked: true }),
        ' its weights: fine-tune it (the paper\'s DAgger)'),
      el('label', { className: 'inline' }, el('input', { type: 'radio', name: 'start', value: 'fresh' }),
        ' a fresh network of its kind')),
    el('label', { text: 'Epochs ' }, el('input', { name: 'epochs', type: 'number', min: 1, max: 100, value: 2 })),
    el('label', { text: 'Moments per epoch ' }, el('input', { name: 'moments_per_epoch', type: 'number', min: 1, placeholder: 'all' })),
    el('button', { type: 'submit', 'data-drive-retrain-start': '', disabled: true, text: 'Merge corrections and retrain' }));
  const section = el('section', { id: 'tab-drive', role: 'tabpanel', className: 'panel', hidden: true,
    'data-drive-state': 'idle' },
    el('p', { className: 'status', 'data-drive-status': '', text: 'No live drive yet.' }), form, live,
    el('p', { className: 'status', 'data-drive-result': '' }), retrain, el('div', { className: 'jobs', 'data-drive-jobs': '' }));
  panels.append(section);
  return section;
}

/** The keys' hint says what Space does in this tab: take over (steering) or nothing (watching). */
function showHint(role) {
  const hint = $('[data-drive-hint]');
  if (role === 'controller') {
    hint.replaceChildren('Hold ', el('kbd', { text: 'Space' }),
      ' (or a gamepad button) to take over; ', el('kbd', { text: '←' }), el('kbd', { text: '→' }),
      ' steer, ', el('kbd', { text: '↑' }), ' faster, ', el('kbd', { text: '↓' }), ' stop; release to hand back. ',
      el('kbd', { text: '1' }), '–', el('kbd', { text: '3' }), ' switch the behavioral mode.');
  } else {
    hint.replaceChildren('This tab only watches: the tab that started the drive steers it (', el('kbd', { text: 'Space' }),
      ' there takes over). Here ', el('kbd', { text: 'Space' }), ' and the arrows do nothing while the drive runs.');
  }
  hint.dataset.role = role;
}

// ------------------------------------------------------------------------------ the session

async function fillModels() {
  const select = $('[data-drive-model]');
  const models = await listModels();
  const was = select.value;
  select.replaceChildren(...models.filter((m) => !m.error).map((m) => el('option', { value: m.name, text: `${m.name} (${m.kind})` })),
    el('option', { value: '', text: 'you drive (expert)' }));
  if (was !== '' && [...select.options].some((o) => o.value === was)) select.value = was;
  const retrainSelect = $('[data-drive-retrain-model]');
  const wanted = retrainSelect.value || drive.retrainModel;
  retrainSelect.replaceChildren(...models.filter((m) => !m.error).map((m) => el('option', { value: m.name, text: `${m.name} (${m.kind})` })));
  if (wanted && [...retrainSelect.options].some((o) => o.value === wanted)) retrainSelect.value = wanted;
  fillGaugeModels($('[data-drive-form]'), models);
}

/** What a retraining would merge, read from the server (so a fresh page knows it too). */
async function refreshCorrections() {
  const c = await getJson('/drive/corrections');
  drive.corrections = c;
  const ready = $('[data-drive-corrections-ready]');
  ready.textContent = c.runs.length
    ? `${c.moments} correction moments from ${c.runs.length} live drive${c.runs.length === 1 ? '' : 's'} are ready to merge.`
    : 'No live drive with corrections yet: drive, hold the takeover where the model errs.';
  ready.dataset.runs = String(c.runs.length);
  if (c.model) chooseRetrainModel(c.model);
  $('[data-drive-retrain-start]').disabled = !c.runs.length || !$('[data-drive-retrain-model]').value;
}

/** The model to retrain defaults to the one that drove (the newest drive's). */
function chooseRetrainModel(name) {
  drive.retrainModel = name;
  const select = $('[data-drive-retrain-model]');
  if ([...select.options].some((o) => o.value === name)) select.value = name;
}

/** The watched (or steered) drive's model and mode, in the form too. */
function showInForm(s) {
  const model = $('[data-drive-model]');
  const value = s.model === 'person' ? '' : s.model;
  if (value !== undefined && value !== null && [...model.options].some((o) => o.value === value)) model.value = value;
  if (s.mode) $('[data-drive-form] [name=mode]').value = s.mode;
}

async function startDrive(e) {
  e.preventDefault();
  const f = new FormData(e.target);
  const body = {
    model: f.get('model') || null, mode: f.get('mode'), condition: f.get('condition'),
    world_seed: Number(f.get('world_seed') || 0), safety: f.get('safety') === 'on', ...gaugeBody(f),
  };
  const started = await guarded('starting the live drive', () => postJson('/drive', body));
  if (!started) return;
  drive.token = started.token;
  sessionStorage.setItem(TOKEN_KEY, JSON.stringify({ name: started.name, token: started.token }));
  show(started);
  connect();
}

async function stopDrive() {
  $('[data-drive-stop]').disabled = true;
  const s = await guarded('stopping the live drive', () => postJson('/drive/stop', { token: drive.token }));
  if (s) ended(s);
}

function show(s) {
  drive.name = s.name;
  drive.model = s.model;
  drive.root.dataset.driveState = s.state;
  const running = s.state === 'driving' || s.state === 'starting';
  $('[data-drive-form]').hidden = running;
  $('[data-drive-live]').hidden = !running;
  $('[data-drive-stop]').disabled = drive.role !== 'controller';
  $('[data-drive-status]').textContent = running
    ? `${s.state === 'starting' ? 'Starting' : 'Driving'} ${s.name}: ${s.model} in ${s.mode} mode`
    : (s.name ? `Last drive: ${s.name} (${s.state})` : 'No live drive yet.');
  for (const b of drive.root.querySelectorAll('[data-drive-mode]')) {
    b.setAttribute('aria-pressed', String(b.dataset.driveMode === s.mode));
    b.disabled = drive.role !== 'controller';
  }
  drive.root.dataset.driveMode = s.mode || '';
  gaugeStatus(s);
  if (s.rerun_url || s.viser_url) drive.views = { rerun: s.rerun_url, viser: s.viser_url };
  if (s.name) showInForm(s);
  if (running && drive.ws) showLiveView(s); else if (!running) hideLiveView();
}

function ended(s) {
  show(s);
  const result = $('[data-drive-result]');
  const why = s.error ? `failed: ${s.error}` : s.reason;
  result.replaceChildren();
  if (s.run_name) {
    const auto = s.autonomy === null ? 'you drove (expert)' : `autonomy ${s.autonomy.toFixed(1)} %`;
    result.append(`${s.frames} frames (${s.seconds.toFixed(1)} s), ${s.corrections} corrections, ${auto}; ended: ${why}.${gaugeResult(s)} `,
      el('a', { href: `?run=${encodeURIComponent(s.run_name)}`, 'data-drive-run': s.run_name, text: `Open ${s.run_name}` }));
    if (s.model !== 'person') chooseRetrainModel(s.model);
  } else {
    result.textContent = `The drive ended (${why}) before any frame was driven.`;
  }
  drive.root.dataset.driveState = 'ended';
  if (drive.ws) drive.ws.close();
  hideLiveView();
  guarded('listing the runs', refreshRuns);
  guarded('looking for corrections to merge', refreshCorrections);
}

// ---------------------------------------------------------------------------- the WebSocket

function connect() {
  if (drive.ws) drive.ws.close();
  const url = new URL(`${API}/drive/ws`, window.location.href);
  url.protocol = url.protocol === 'https:' ? 'wss:' : 'ws:';
  if (drive.token) url.searchParams.set('token', drive.token);
  const ws = new WebSocket(url);
  ws.binaryType = 'blob';
  drive.ws = ws;
  ws.onmessage = (e) => (typeof e.data === 'string' ? onMessage(JSON.parse(e.data)) : onFrame(e.data));
  ws.onclose = () => {
    if (drive.ws !== ws) return; // a socket this page replaced: the new one's role stands
    drive.ws = null;
    hideLiveView();
    drive.role = 'none';
    drive.root.dataset.driveRole = 'none';
  };
}

function onMessage(m) {
  if (m.type === 'hello') {
    drive.role = m.role;
    drive.root.dataset.driveRole = m.role;
    $('[data-drive-role]').textContent = m.role === 'controller' ? 'this tab steers' : `watching only: ${m.reason}`;
    showHint(m.role);
    show(m.status);
  } else if (m.type === 'tick') {
    onTick(m);
  } else if (m.type === 'status') {
    if (m.state !== drive.root.dataset.driveState) show(m);
  } else if (m.type === 'ended') {
    ended(m);
  } else if (m.type === 'error') {
    showError(new DriveError(m.detail), 'steering the drive');
  }
}

function onTick(m) {
  drive.lastTick = m;
  const op = $('[data-drive-operation]');
  op.textContent = m.operation;
  op.dataset.operation = m.operation;
  op.style.color = operationColor(m.operation);
  drive.root.dataset.operation = m.operation;
  drive.root.dataset.frame = String(m.frame);
  drawGauge(m, $('[data-drive-camera]'));
  $('[data-drive-autonomy]').textContent = m.autonomy === null ? '—' : `${m.autonomy.toFixed(1)} %`;
  $('[data-drive-corrections]').textContent = String(m.corrections);
  $('[data-drive-rate]').textContent = `${m.rate_hz.toFixed(1)} Hz ±${m.jitter_ms.toFixed(1)} ms · ${m.speed.toFixed(1)} m/s`;
  if (drive.root.dataset.driveMode !== m.behavioral) show({ ...statusOf(), mode: m.behavioral });
  if (drive.pressAt !== null && m.operation === 'correctional' && m.input_seq >= drive.pressSeq) {
    const ms = performance.now() - drive.pressAt; // key press -> a frame driven by it, seen here
    drive.pressAt = null;
    drive.root.dataset.latencyMs = ms.toFixed(1);
    $('[data-drive-latency]').textContent = `takeover seen after ${ms.toFixed(0)} ms`;
  }
}

const statusOf = () => ({ name: drive.name, model: drive.model, state: drive.root.dataset.driveState });

async function onFrame(blob) {
  const bitmap = await createImageBitmap(blob);
  drawCamera($('[data-drive-camera]'), bitmap, drive.lastTick);
  drawLiveFrame(bitmap, drive.lastTick);
  bitmap.close();
}

// ------------------------------------------------------------------------ keys and gamepad

function hands() {
  const k = drive.keys;
  let takeover = k.has(' ') || k.has('ArrowLeft') || k.has('ArrowRight') || k.has('ArrowUp') || k.has('ArrowDown');
  let steer = 0.5 + (k.has('ArrowRight') ? STEER_KEY : 0) - (k.has('ArrowLeft') ? STEER_KEY : 0);
  let motor = k.has('ArrowDown') ? 0.5 : CRUISE + (k.has('ArrowUp') ? 0.12 : 0);
  for (const pad of (navigator.getGamepads ? navigator.getGamepads() : [])) {
    if (!pad || !pad.connected) continue;
    const held = pad.buttons.some((b) => b.pressed);
    if (!held) continue;
    takeover = true;
    steer = 0.5 + 0.5 * (pad.axes[0] || 0);
    const push = Math.max(pad.buttons[7] ? pad.buttons[7].value : 0, -(pad.axes[1] || 0), 0);
    motor = push > 0.05 ? 0.5 + 0.5 * push : CRUISE; // right trigger or stick forward
  }
  const clip = (v) => Math.max(0, Math.min(1, v));
  return { takeover, steer: clip(steer), motor: clip(motor) };
}

function sendInput(force = false) {
  if (drive.role !== 'controller' || !drive.ws || drive.ws.readyState !== WebSocket.OPEN) return;
  const h = hands();
  const key = JSON.stringify(h);
  const now = performance.now();
  if (!force && key === drive.lastInput && now - drive.lastSent < HEARTBEAT_MS) return;
  drive.seq += 1;
  drive.ws.send(JSON.stringify({ type: 'input', seq: drive.seq, ...h }));
  drive.lastInput = key;
  drive.lastSent = now;
}

const typing = (t) => t && (t.tagName === 'INPUT' || t.tagName === 'SELECT' || t.tagName === 'TEXTAREA');
const DRIVE_KEYS = new Set([' ', 'ArrowLeft', 'ArrowRight', 'ArrowUp', 'ArrowDown']);

function onKey(e) {
  if (drive.root.dataset.driveState !== 'driving' || typing(e.target)) return;
  if (drive.role !== 'controller') {
    // watching: the hint says Space does nothing here, so the recorded run's playback (behind
    // the live view) does not toggle either
    if (drive.ws && !drive.root.hidden && DRIVE_KEYS.has(e.key)) {
      e.preventDefault();
      e.stopImmediatePropagation();
    }
    return;
  }
  if (e.type === 'keydown' && ['1', '2', '3'].includes(e.key)) {
    drive.ws.send(JSON.stringify({ type: 'mode', mode: MODES[Number(e.key) - 1] }));
  } else if (DRIVE_KEYS.has(e.key)) {
    if (e.type === 'keydown') {
      if (!drive.keys.size && !e.repeat) {
        drive.pressAt = performance.now();
        drive.pressSeq = drive.seq + 1;
      }
      drive.keys.add(e.key);
    } else {
      drive.keys.delete(e.key);
    }
    sendInput(true);
  } else {
    return;
  }
  e.preventDefault();
  e.stopImmediatePropagation(); // the timeline's Space and arrows wait while you drive
}

// ------------------------------------------------------------------------------- DAgger

async function retrain(e) {
  e.preventDefault();
  const f = new FormData(e.target);
  const model = String(f.get('model') || '');
  const fineTune = f.get('start') !== 'fresh';
  const body = { model, fine_tune: fineTune, epochs: Number(f.get('epochs') || 2) };
  if (f.get('moments_per_epoch')) body.moments_per_epoch = Number(f.get('moments_per_epoch'));
  const button = $('[data-drive-retrain-start]');
  button.disabled = true;
  const answer = await guarded('starting the retraining', () => postJson('/drive/retrain', body));
  button.disabled = false;
  if (!answer) return;
  toast(`${answer.added_moments} correction moments from ${answer.added_runs.length} live drives join the training set`, { kind: 'info' });
  const how = answer.fine_tuned ? `fine-tune ${answer.base_model}` : `fresh ${answer.job.params.kind}`;
  const card = jobCard($('[data-drive-jobs]'), answer.job, `retrain → ${answer.model} (${how}, ${body.epochs} epochs)`);
  const curves = el('div', { className: 'loss-curves', 'data-loss-curves': answer.job.id });
  const summary = el('p', { className: 'job-summary', 'data-drive-job-summary': answer.job.id,
    text: `${answer.fine_tuned ? `Starts from ${answer.base_model}'s weights` : 'Starts from a fresh network'}; `
      + `+${answer.added_moments} correction moments from ${answer.added_runs.length} live drives.` });
  card.element.append(summary, curves);
  card.element.scrollIntoView({ block: 'nearest' }); // the new card, in view in the tab
  let shown = -1;
  let busy = false; // one read of the history at a time: progress events come many a second
  const refresh = async (j) => {
    const records = await trainingHistory(j);
    if (records.length !== shown) {
      shown = records.length;
      drawTrainingCurves(curves, records);
    }
    return records;
  };
  const onUpdate = async (j) => {
    card.update(j);
    if (busy) return;
    busy = true;
    await guarded('reading the loss curves', () => refresh(j));
    busy = false;
  };
  const job = await followJob(answer.job.id, onUpdate);
  const records = await guarded('reading the loss curves', () => refresh(job));
  const last = records && records[records.length - 1];
  if (last) {
    const val = last.val_loss === null || last.val_loss === undefined ? '—' : last.val_loss.toFixed(4);
    summary.textContent = `${answer.model}: ${how} on +${answer.added_moments} correction moments; `
      + `epoch ${last.epoch}, training loss ${last.train_loss.toFixed(4)}, validation loss ${val}.`;
    summary.dataset.epochs = String(last.epoch);
  }
  if (announce(job, `retraining ${answer.model}`)) {
    await guarded('listing the models', refreshModels);
    await guarded('listing the models', fillModels);
    $('[data-drive-model]').value = answer.model;
  }
}

function openViews(e) {
  if (!e.target.open || !drive.views) return;
  const box = $('[data-drive-view-frames]');
  box.replaceChildren();
  // one view a row: side by side in the Drive column (a third of 1280 px) each was too narrow
  // to show anything but viser's own panel
  box.style.gridTemplateColumns = '1fr';
  for (const [name, url] of Object.entries(drive.views)) {
    if (!url) continue;
    const u = new URL(url, window.location.href);
    if (name === 'rerun') u.searchParams.set('renderer', 'webgl');
    const frame = el('iframe', { title: `${name} live view`, src: u.toString() });
    frame.dataset.driveView = name;
    frame.style.width = '100%';
    frame.style.height = '420px';
    if (name === 'viser') {
      // viser lays itself out for phones below ~576 px (its panel then covers the scene):
      // render it twice as wide and show it at half size, so the column shows the scene
      const pane = el('div', { 'data-drive-view-pane': name });
      pane.style.height = '300px';
      pane.style.overflow = 'hidden';
      Object.assign(frame.style, { width: '200%', height: '600px', transform: 'scale(0.5)',
        transformOrigin: '0 0' });
      pane.append(frame);
      box.append(pane);
      continue;
    }
    box.append(frame);
  }
}

async function resume() {
  const s = await getJson('/drive');
  // the person pressed Start while this asked: that drive is connected already, and a second
  // socket would replace the steering one (closing it ends the drive)
  if (drive.ws) return;
  if (s.state === 'idle') { hideLiveView(); return; }
  const saved = JSON.parse(sessionStorage.getItem(TOKEN_KEY) || 'null');
  drive.token = saved && saved.name === s.name ? saved.token : null;
  if (s.state === 'ended') { ended(s); return; }
  show(s);
  connect();
}

function init() {
  const panels = document.getElementById('panels');
  if (!panels) return;
  drive.root = buildPanel(panels);
  $('[data-drive-form]').addEventListener('submit', startDrive);
  $('[data-drive-retrain]').addEventListener('submit', retrain);
  $('[data-drive-stop]').addEventListener('click', stopDrive);
  $('[data-drive-views]').addEventListener('toggle', openViews);
  for (const b of drive.root.querySelectorAll('[data-drive-mode]')) {
    b.addEventListener('click', () => drive.ws && drive.ws.send(JSON.stringify({ type: 'mode', mode: b.dataset.driveMode })));
  }
  window.addEventListener('keydown', onKey, true);
  window.addEventListener('keyup', onKey, true);
  window.addEventListener('blur', () => { drive.keys.clear(); sendInput(true); });
  setInterval(() => sendInput(false), INPUT_MS);
  subscribe('models', () => guarded('listing the models', fillModels));
  document.addEventListener('DOMContentLoaded', () => {
    if (window.location.hash === '#drive') document.querySelector('[role=tab][data-tab=drive]').click();
    guarded('listing the models', fillModels)
      .then(() => guarded('looking for corrections to merge', refreshCorrections))
      .then(() => guarded('looking for a live drive', resume));
  });
}

init();
