// The live drive's disagreement gauge: how much the driving model and a second model (chosen in
// the drive form) disagree about the moment now, and a cue above a threshold, so the person knows
// when to take over. The server computes the disagreement and the cue (multinet/takeover_cue.py)
// and sends both in every tick; this module only draws them: a bar on a log scale with the
// threshold marked, a red outline around the cameras while the cue is on (optional), and a short
// WebAudio beep when it comes on (optional). The drive's result says how many takeovers the cue
// prompted (a takeover within the window after a cue), as the server counted them.

import { el } from './live-view.js';
import { operationColor } from './modes.js';

const LOG_MIN = -7; // the bar's left end: a disagreement of 1e-7
const LOG_MAX = -1; // its right end: 1e-1 (outputs are in [0, 1]; their MSE rarely passes it)
const BEEP_HZ = 880;
const BEEP_S = 0.12;

let audio = null; // an AudioContext, made on the click that starts a drive (browsers require it)
let wasOn = false;
let root = null;

/** The drive form's gauge fields, put before its submit button. */
export function addGaugeFields(form) {
  const fields = el('fieldset', { 'data-gauge-fields': '' },
    el('legend', { text: 'Disagreement gauge (optional)' }),
    el('label', { text: 'Second model ' }, el('select', { name: 'second_model', 'data-gauge-model': '' },
      el('option', { value: '', text: 'none' }))),
    el('label', { text: 'Cue at disagreement ≥ ' }, el('input', {
      name: 'cue_threshold', type: 'number', min: 0, step: 'any', placeholder: 'no cue', value: '0.002' })),
    el('label', { text: 'Prompted if taken over within (s) ' }, el('input', {
      name: 'cue_window_s', type: 'number', min: 0.1, max: 60, step: 'any', value: '2' })),
    el('label', { className: 'inline' }, el('input', { type: 'checkbox', name: 'cue_visual', checked: true }), ' visual cue'),
    el('label', { className: 'inline' }, el('input', { type: 'checkbox', name: 'cue_audible' }), ' beep'));
  form.querySelector('[type=submit]').before(fields);
}

/** The second-model choice lists the workspace's usable models. */
export function fillGaugeModels(form, models) {
  const select = form.querySelector('[data-gauge-model]');
  const was = select.value;
  select.replaceChildren(el('option', { value: '', text: 'none' }),
    ...models.filter((m) => !m.error).map((m) => el('option', { value: m.name, text: `${m.name} (${m.kind})` })));
  if ([...select.options].some((o) => o.value === was)) select.value = was;
}

/** The gauge's part of the POST /drive body, from the form; the page's cue choices are kept. */
export function gaugeBody(f) {
  const second = f.get('second_model') || null;
  const threshold = Number(f.get('cue_threshold'));
  const body = { second_model: second };
  if (second && f.get('cue_threshold') !== '' && threshold > 0) body.cue_threshold = threshold;
  if (second && Number(f.get('cue_window_s')) > 0) body.cue_window_s = Number(f.get('cue_window_s'));
  cues.visual = f.get('cue_visual') === 'on';
  cues.audible = f.get('cue_audible') === 'on';
  if (cues.audible && !audio && window.AudioContext) audio = new AudioContext(); // in the click
  wasOn = false;
  return body;
}

const cues = { visual: true, audible: false, threshold: null };

/** The gauge (bar, value, threshold mark) for the live panel. */
export function gaugeView() {
  root = el('div', { className: 'gauge', 'data-gauge': '', hidden: true },
    el('span', { className: 'muted', text: 'disagreement ' }),
    el('span', { className: 'gauge-bar' }, el('i', { 'data-gauge-fill': '' }), el('b', { 'data-gauge-mark': '' })),
    el('span', { 'data-gauge-value': '', text: '—' }));
  return root;
}

const position = (v) => Math.max(0, Math.min(1, (Math.log10(v) - LOG_MIN) / (LOG_MAX - LOG_MIN)));

/** A status (hello, status, ended) says whether this drive has a gauge, and its threshold. */
export function gaugeStatus(s) {
  if (!root) return;
  root.hidden = !s.second_model;
  cues.threshold = s.cue ? s.cue.threshold : null;
  const mark = root.querySelector('[data-gauge-mark]');
  mark.hidden = cues.threshold === null;
  if (cues.threshold !== null) mark.style.left = `${(position(cues.threshold) * 100).toFixed(1)}%`;
}

function beep() {
  if (!audio) return;
  const osc = audio.createOscillator();
  const gain = audio.createGain();
  osc.frequency.value = BEEP_HZ;
  gain.gain.setValueAtTime(0.2, audio.currentTime);
  gain.gain.exponentialRampToValueAtTime(0.001, audio.currentTime + BEEP_S);
  osc.connect(gain).connect(audio.destination);
  osc.start();
  osc.stop(audio.currentTime + BEEP_S);
}

/** Draw a tick's disagreement and cue; `camera` is the Drive tab's camera canvas. */
export function drawGauge(tick, camera) {
  if (!root || tick.disagreement === undefined) return;
  const v = tick.disagreement;
  root.hidden = false;
  root.dataset.cue = String(Boolean(tick.cue));
  root.dataset.value = v === null ? '' : String(v);
  root.querySelector('[data-gauge-value]').textContent = v === null ? '—' : v.toExponential(2);
  const fill = root.querySelector('[data-gauge-fill]');
  fill.style.width = v === null || v <= 0 ? '0%' : `${(position(v) * 100).toFixed(1)}%`;
  const on = Boolean(tick.cue);
  // an outline, outside the border that shows the operation mode: on both cameras, the Drive
  // tab's and the large live view's (where the person looks)
  for (const c of [camera, document.querySelector('[data-live-camera]')]) {
    if (c) c.style.outline = on && cues.visual ? `4px solid ${operationColor('correctional')}` : '';
  }
  if (on && !wasOn) {
    root.dataset.cues = String(Number(root.dataset.cues || 0) + 1);
    if (cues.audible) beep();
  }
  wasOn = on;
}

/** The result line's words about the cue, from the ended drive's status. */
export function gaugeResult(s) {
  if (!s.cue) return s.second_model ? ` Gauge against ${s.second_model} (no cue).` : '';
  const c = s.cue;
  const first = c.first_cue_frame === null ? 'no cue' : `first cue at frame ${c.first_cue_frame}`;
  return ` Cue against ${s.second_model}: ${c.cues} cues, ${first}; prompted takeovers ${c.prompted_takeovers}`
    + ` (of ${c.prompted_takeovers + c.unprompted_takeovers}) within ${c.window_s} s.`;
}
