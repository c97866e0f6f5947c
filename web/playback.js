// Playing the run at its frame rate, and the keys that move the playhead:
// Left/Right one frame (Shift: ten), Space play/pause, Home/End the first and last frame.
// The speed (state.speed, 0.25x to 4x) scales the frame rate; changing it while playing goes on
// from the frame shown.
// Label keys ([ ] 1 2 3 Ctrl+Z) are passed to labels.js.

import { labelKey } from './labels.js';
import { frames, momentLoaded } from './moment.js';
import { playFrame, playStride } from './play-clock.js';
import { seek, state, subscribe, update } from './state.js';

const LOOKAHEAD_S = 0.8; // frames asked ahead while playing, in the viewer's seconds

let startedAt = 0;
let startFrame = 0;

function tick(now) {
  if (!state.playing) return;
  const rate = ((state.detail && state.detail.frame_rate) || 30) * state.speed;
  const clock = startFrame + Math.floor(((now - startedAt) / 1000) * rate);
  if (clock >= state.frames - 1) {
    seek(state.frames - 1);
    update({ playing: false });
    return;
  }
  frames.setStride(playStride(rate, frames.throughput()));
  document.body.dataset.playStride = String(frames.stride); // what playback asks for (tests)
  const frame = playFrame(state.frame, clock, rate, momentLoaded, frames.stride);
  if (frame !== state.frame) seek(frame);
  requestAnimationFrame(tick);
}

export function setPlaying(on) {
  if (on && state.frame >= state.frames - 1) seek(0);
  update({ playing: Boolean(on) && state.frames > 0 });
}

function typing(target) {
  const tag = target && target.tagName;
  return tag === 'INPUT' || tag === 'SELECT' || tag === 'TEXTAREA' || (target && target.isContentEditable);
}

function onKey(e) {
  if (!state.run || typing(e.target) || e.altKey) return;
  const step = e.shiftKey ? 10 : 1;
  let handled = true;
  switch (e.key) {
    case 'ArrowLeft': update({ playing: false }); seek(state.frame - step); break;
    case 'ArrowRight': update({ playing: false }); seek(state.frame + step); break;
    case 'Home': seek(0); break;
    case 'End': seek(state.frames - 1); break;
    case ' ': setPlaying(!state.playing); break;
    default: handled = labelKey(e);
  }
  if (handled) e.preventDefault();
}

export function initPlayback(button) {
  window.addEventListener('keydown', onKey);
  button.addEventListener('click', () => setPlaying(!state.playing));
  subscribe('playing', (playing) => {
    button.textContent = playing ? '❚❚' : '▶';
    button.setAttribute('aria-label', playing ? 'pause' : 'play');
    button.dataset.playing = String(playing);
    lookahead();
    if (playing) {
      startedAt = performance.now();
      startFrame = state.frame;
      requestAnimationFrame(tick);
    }
  });
  subscribe('run', () => update({ playing: false }));
  subscribe('speed', () => { startedAt = performance.now(); startFrame = state.frame; lookahead(); });
}

/** While playing, the frame cache asks further ahead the faster the speed (4x: 0.8 s is 96 frames). */
function lookahead() {
  const rate = ((state.detail && state.detail.frame_rate) || 30) * state.speed;
  frames.setLookahead(state.playing ? rate * LOOKAHEAD_S : 0);
  if (!state.playing) frames.setStride(1);
}
