// The large live view: while a drive runs, the centre of the page shows its live camera with
// the predicted path (what the Drive tab's small camera shows), not the recorded run that was
// open before; when the drive ends the centre goes back to that run. Every tab connected to
// the drive shows it (the one that steers and those that watch).
//
// The camera drawing is here once: the Drive tab's small canvas and this large one both call
// `drawCamera` with the same frame and tick, so they cannot disagree.

import { fallbackColor, modelColor, operationColor } from './modes.js';
const SCALE = 4; // the large canvas draws the 168 x 94 camera four times as large

let root = null;

/** A DOM element: `text` its text, `data-*` and `aria-label` attributes, the rest properties. */
export function el(tag, attrs = {}, ...children) {
  const node = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (k === 'text') node.textContent = v;
    else if (k.startsWith('data-') || k === 'aria-label') node.setAttribute(k, v);
    else node[k] = v;
  }
  node.append(...children);
  return node;
}

const pathColor = (tick) => (tick.model ? modelColor(tick.model) : fallbackColor());

/** Draw one camera frame and the tick's predicted path (camera pixels) onto `canvas`. */
export function drawCamera(canvas, bitmap, tick) {
  const g = canvas.getContext('2d');
  g.drawImage(bitmap, 0, 0, canvas.width, canvas.height);
  if (!tick) return;
  canvas.style.borderColor = operationColor(tick.operation);
  if (!tick.pixels) return;
  const sx = canvas.width / tick.width;
  const sy = canvas.height / tick.height;
  g.strokeStyle = pathColor(tick); // the one palette: the driving model's colour
  g.lineWidth = Math.max(3, sx);
  g.lineJoin = 'round';
  g.beginPath();
  let started = false;
  for (const p of tick.pixels) {
    if (!p) continue;
    if (started) g.lineTo(p[0] * sx, p[1] * sy); else g.moveTo(p[0] * sx, p[1] * sy);
    started = true;
  }
  g.stroke();
}

function build() {
  const center = document.querySelector('main.center');
  if (!center) return null;
  const canvas = el('canvas', { width: 168 * SCALE, height: 94 * SCALE, 'data-live-camera': '',
    'aria-label': 'live camera with the predicted path' });
  const section = el('section', { id: 'live-view', className: 'card live-view', hidden: true,
    'aria-label': 'the live drive' },
  el('div', { className: 'moment-head' },
    el('strong', { 'data-live-title': '', text: 'Live drive' }),
    el('span', { className: 'legend' }, el('i', { className: 'swatch live-path' }), ' predicted path · border: ',
      el('span', { 'data-live-operation': '', text: '—' }))),
  canvas,
  el('p', { className: 'hint', 'data-live-note': '',
    text: 'The recorded run comes back here when the drive ends.' }));
  center.prepend(section);
  return section;
}

/** Show the live drive in the centre (the run's moment and plots step aside). */
export function showLiveView(status) {
  root = root || build();
  if (!root) return;
  root.hidden = false;
  document.body.dataset.live = 'true';
  const who = status.model === 'person' ? 'you drive' : `${status.model} drives`;
  root.querySelector('[data-live-title]').textContent = `Live: ${status.name} · ${who} in ${status.mode} mode`;
}

/** The drive ended (or this tab left it): the centre shows the open run again. */
export function hideLiveView() {
  if (root) root.hidden = true;
  delete document.body.dataset.live;
}

/** A new live frame for the large view (ignored while it is hidden). */
export function drawLiveFrame(bitmap, tick) {
  if (!root || root.hidden) return;
  const canvas = root.querySelector('[data-live-camera]');
  drawCamera(canvas, bitmap, tick);
  root.dataset.frame = tick ? String(tick.frame) : '';
  if (tick) {
    const op = root.querySelector('[data-live-operation]');
    op.textContent = tick.operation;
    op.style.color = operationColor(tick.operation);
    root.querySelector('.swatch.live-path').style.background = pathColor(tick);
  }
}
