// The timeline's transport beside the play button: the playback speed (0.25x-4x) and a box to
// jump to a frame or a time. A jump the run cannot take is said under the box, not clamped.

import { JumpError, SPEEDS, parseJump } from './jump.js';
import { seek, state, subscribe, update } from './state.js';

function speedChoice() {
  const select = document.createElement('select');
  select.dataset.speed = '';
  select.setAttribute('aria-label', 'playback speed');
  select.title = 'playback speed';
  select.replaceChildren(...SPEEDS.map((s) => new Option(`${s}×`, String(s))));
  select.value = String(state.speed);
  select.addEventListener('change', () => update({ speed: Number(select.value) }));
  subscribe('speed', () => { select.value = String(state.speed); });
  return select;
}

function jumpBox() {
  const form = document.createElement('form');
  form.className = 'jump';
  form.dataset.jump = '';
  form.noValidate = true;
  let jumping = false; // the playhead moves because of this box (its text is then cleared by it)
  const input = document.createElement('input');
  Object.assign(input, { type: 'text', name: 'to', placeholder: "frame or 4.5s", size: 9 });
  input.setAttribute('aria-label', 'jump to a frame or a time');
  input.title = 'jump to a frame (120) or a time (4.5s, 1:02); Enter';
  const message = document.createElement('span');
  message.className = 'jump-error error-text';
  message.dataset.jumpError = '';
  form.append(input, message);
  form.addEventListener('submit', (e) => {
    e.preventDefault();
    if (!state.frames) return;
    const rate = (state.detail && state.detail.frame_rate) || 30;
    try {
      const frame = parseJump(input.value, state.frames, rate);
      jumping = true;
      seek(frame);
      jumping = false;
      clear();
      input.blur(); // the arrow keys step frames again
    } catch (err) {
      if (!(err instanceof JumpError)) throw err;
      message.textContent = err.message;
      input.setAttribute('aria-invalid', 'true');
    }
  });
  input.addEventListener('input', () => { message.textContent = ''; input.removeAttribute('aria-invalid'); });
  // What the box says belongs to one jump: once taken, or once the playhead moves by other
  // means (or another run opens), the box is empty again rather than naming a stale place.
  function clear() {
    input.value = '';
    message.textContent = '';
    input.removeAttribute('aria-invalid');
  }
  const typing = () => document.activeElement === input && !input.hasAttribute('aria-invalid');
  subscribe(['frame', 'run'], () => { if (!jumping && !typing()) clear(); });
  return form;
}

export function initTransport(root) {
  const bar = root.querySelector('.transport');
  const play = bar.querySelector('button[data-play]');
  play.after(speedChoice(), jumpBox());
}
