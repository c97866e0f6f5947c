// Marker lanes under the timeline: where in the run something is worth a look, one lane each,
// each toggled by its box and remembered in this browser: review marks (the labels' reviewed
// ranges), each compared model's worst moments and the two models' largest disagreements (the
// server's /scores, as Compare has them), the health report's findings for this run, and the
// takeovers (where a correction starts) with the live drive's take-over cues where the run
// recorded them. A click on a lane jumps to the nearest marker there; elsewhere to the frame.
// Every number is the server's; this module only places them.

import { getHealthReport } from './api.js';
import { guarded } from './errors.js';
import { markerColor, modelColor, operationColor } from './modes.js';
import { addPainter, invalidate } from './render.js';
import { seek, state, subscribe } from './state.js';

const ROW = 7; // px per lane row (a lane with no markers takes none: the images keep their size)
const GAP = 1;
const NEAR_PX = 6; // a click this close to a marker goes to it
const STORE = 'multinet-view:lanes';
export const LANES = [
  { id: 'review', label: 'reviewed' },
  { id: 'worst', label: 'worst moments' },
  { id: 'disagree', label: 'disagreement' },
  { id: 'health', label: 'health findings' },
  { id: 'takeover', label: 'takeovers · cues' },
];

let canvas;
let box;
let on = new Set(LANES.map((l) => l.id));
let health = { run: '', version: -1, findings: [] };
let rows = []; // [{id, label, marks: [{start, stop, color, title}]}] as drawn

function readOn() {
  try {
    const v = JSON.parse(localStorage.getItem(STORE) || 'null');
    if (Array.isArray(v)) on = new Set(v.filter((id) => LANES.some((l) => l.id === id)));
  } catch { /* storage off: every lane on */ }
}

function saveOn() {
  try { localStorage.setItem(STORE, JSON.stringify([...on])); } catch { /* storage off */ }
}

/** The marks of every lane that is on, from what the page already holds. */
function laneRows() {
  const out = [];
  const scores = state.scores && state.scores.run === state.run ? state.scores : null;
  const add = (id, label, marks) => out.push({ id, label, marks });
  if (on.has('review')) {
    const color = markerColor('review');
    const marks = ((state.labels && state.labels.reviewed) || []).map((r) => ({ start: r.start, stop: r.stop, color, title: `reviewed ${r.start}–${r.stop - 1}` }));
    add('review', 'reviewed', marks);
  }
  if (on.has('worst')) {
    const names = state.chosen.filter((n) => scores && scores.models && scores.models[n]);
    if (!names.length) add('worst', 'worst moments', []);
    for (const name of names) {
      const marks = (scores.models[name].worst || []).map((w) => ({ start: w.frame, stop: w.frame + 1, color: modelColor(name), title: `${name}: error ${w.error.toFixed(4)} at ${w.frame}` }));
      add('worst', `worst: ${name}`, marks);
    }
  }
  if (on.has('disagree')) {
    const d = scores && scores.disagreement;
    const marks = ((d && d.top) || []).map((t) => ({ start: t.frame, stop: t.frame + 1, color: markerColor('disagree'), title: `${d.models.join(' vs ')}: ${t.score.toFixed(4)} at ${t.frame}` }));
    add('disagree', d ? `disagree: ${d.models.join('/')}` : 'disagreement', marks);
  }
  if (on.has('health')) {
    const marks = (health.run === state.run ? health.findings : []).map((f) => ({ start: f.start, stop: f.stop, color: markerColor('health'), title: `${f.kind} ${f.start}–${f.stop - 1}: ${f.message}` }));
    add('health', 'health', marks);
  }
  if (on.has('takeover')) add('takeover', 'takeovers · cues', takeoverMarks());
  return out;
}

/** Where a correction starts (the server's operation segments) and the drive's cue onsets. */
function takeoverMarks() {
  const d = state.detail;
  if (!d) return [];
  const marks = (d.operation_segments || [])
    .filter((s) => s.mode === 'correctional')
    .map((s) => ({ start: s.start, stop: s.start + 1, color: operationColor('correctional'), title: `takeover at ${s.start}` }));
  const cue = d.attrs && d.attrs.live && d.attrs.live.cue;
  const onsets = (cue && (cue.onsets || (cue.first_cue_frame !== null && cue.first_cue_frame !== undefined ? [cue.first_cue_frame] : []))) || [];
  for (const f of onsets) marks.push({ start: f, stop: f + 1, color: markerColor('cue'), title: `take-over cue at ${f}`, cue: true });
  return marks;
}

function layout() {
  const all = laneRows();
  rows = all.filter((r) => r.marks.length);
  for (const input of box.querySelectorAll('input[data-lane]')) {
    const n = all.filter((r) => r.id === input.dataset.lane).reduce((k, r) => k + r.marks.length, 0);
    input.parentElement.querySelector('.lane-count').textContent = on.has(input.dataset.lane) ? ` (${n})` : '';
  }
  const dpr = window.devicePixelRatio || 1;
  const h = rows.length ? rows.length * (ROW + GAP) : 0;
  canvas.hidden = !rows.length;
  canvas.style.height = `${h}px`;
  canvas.width = Math.round(canvas.clientWidth * dpr);
  canvas.height = Math.round(h * dpr);
  const total = h + (rows.length ? 1 : 0);
  document.documentElement.style.setProperty('--lanes-h', `${total}px`);
  canvas.dataset.lanes = all.map((r) => `${r.id}:${r.marks.length}`).join(',');
  invalidate();
}

function paint() {
  if (!canvas || canvas.hidden || !state.frames) return;
  const dpr = window.devicePixelRatio || 1;
  const g = canvas.getContext('2d');
  const w = canvas.width / dpr;
  g.setTransform(dpr, 0, 0, dpr, 0, 0);
  g.clearRect(0, 0, w, canvas.height / dpr);
  const xOf = (f) => (f / state.frames) * w;
  g.font = '7px system-ui, sans-serif';
  g.textBaseline = 'middle';
  rows.forEach((row, i) => {
    const y = i * (ROW + GAP);
    g.fillStyle = '#f3f4f6';
    g.fillRect(0, y, w, ROW);
    for (const m of row.marks) {
      g.fillStyle = m.color;
      const x0 = xOf(m.start);
      g.fillRect(x0 - (m.stop - m.start <= 1 ? 1 : 0), m.cue ? y : y + 1, Math.max(xOf(m.stop) - x0, 2), m.cue ? ROW : ROW - 2);
    }
    g.fillStyle = 'rgba(59,65,73,0.85)';
    g.fillText(row.label, 3, y + ROW / 2);
  });
  const x = xOf(state.frame + 0.5);
  g.fillStyle = '#111';
  g.fillRect(Math.round(x) - 1, 0, 2, canvas.height / dpr);
}

/** A click: the nearest marker of the lane under the pointer (within a few px), else the frame. */
function click(e) {
  if (!state.frames) return;
  const rect = canvas.getBoundingClientRect();
  const x = e.clientX - rect.left;
  const row = rows[Math.min(rows.length - 1, Math.floor((e.clientY - rect.top) / (ROW + GAP)))];
  const frame = Math.floor((x / rect.width) * state.frames);
  let best = null;
  for (const m of (row && row.marks) || []) {
    const mx = (((m.start + Math.min(m.stop, m.start + 1)) / 2) / state.frames) * rect.width;
    if (Math.abs(mx - x) <= NEAR_PX && (!best || Math.abs(mx - x) < best.d)) best = { d: Math.abs(mx - x), m };
  }
  seek(best ? best.m.start : frame);
  canvas.dataset.jumped = best ? `${row.id}:${best.m.start}` : `frame:${frame}`;
}

function toggles() {
  box.replaceChildren(...LANES.map((l) => {
    const label = document.createElement('label');
    label.className = 'inline lane-toggle';
    const cb = document.createElement('input');
    cb.type = 'checkbox';
    cb.checked = on.has(l.id);
    cb.dataset.lane = l.id;
    cb.addEventListener('change', () => {
      if (cb.checked) on.add(l.id); else on.delete(l.id);
      saveOn();
      if (l.id === 'health' && cb.checked) refreshHealth();
      layout();
    });
    const sw = document.createElement('i');
    sw.className = 'swatch';
    sw.style.background = l.id === 'takeover' ? operationColor('correctional') : markerColor(l.id);
    const count = document.createElement('span');
    count.className = 'lane-count muted';
    label.append(cb, sw, l.label, count);
    return label;
  }));
}

/** The health report's findings for the open run (the server caches the report per labels). */
async function refreshHealth() {
  if (!on.has('health') || !state.run) return;
  const run = state.run;
  const version = state.labels ? state.labels.version : -1;
  if (health.run === run && health.version === version) return;
  const report = await guarded('reading the health report', getHealthReport);
  if (!report || run !== state.run) return;
  const mine = (report.runs || []).find((r) => r.run === run);
  health = { run, version, findings: (mine && mine.findings) || [] };
  layout();
}

export function initMarkerLanes(root) {
  canvas = root.querySelector('[data-marker-lanes]');
  box = root.querySelector('[data-lane-toggles]');
  readOn();
  toggles();
  canvas.addEventListener('click', click);
  let width = 0;
  new ResizeObserver(() => { // only a new width lays the lanes out again (their height is ours)
    if (canvas.parentElement.clientWidth !== width) { width = canvas.parentElement.clientWidth; layout(); }
  }).observe(canvas.parentElement);
  subscribe(['scores', 'chosen', 'detail', 'models'], layout);
  subscribe(['labels', 'run'], () => { layout(); refreshHealth(); });
  subscribe('frame', invalidate);
  addPainter(paint);
  layout();
}
