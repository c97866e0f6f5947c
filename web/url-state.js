// The address bar holds the run, the frame and the compared models, so a link opens the same
// moment. Frame changes replace the history entry (throttled: browsers limit replaceState);
// opening another run pushes one, so Back returns to the previous run.

import { state, subscribe } from './state.js';

const THROTTLE_MS = 250;

export function readUrl() {
  const q = new URLSearchParams(window.location.search);
  const frame = Number.parseInt(q.get('frame') || '', 10);
  const models = (q.get('models') || '').split(',').filter(Boolean);
  return { run: q.get('run'), frame: Number.isFinite(frame) ? frame : 0, models };
}

function urlFor() {
  const q = new URLSearchParams();
  if (state.run) q.set('run', state.run);
  if (state.run) q.set('frame', String(state.frame));
  if (state.chosen.length) q.set('models', state.chosen.join(','));
  const s = q.toString();
  return s ? `?${s}` : window.location.pathname;
}

export function installUrlState() {
  let timer = null;
  let lastRun = readUrl().run;
  const write = () => {
    timer = null;
    const url = urlFor();
    if (url === window.location.search) return;
    if (state.run !== lastRun) {
      window.history.pushState(null, '', url);
      lastRun = state.run;
    } else {
      window.history.replaceState(null, '', url);
    }
  };
  subscribe(['frame', 'run', 'chosen'], () => {
    if (!timer) timer = setTimeout(write, THROTTLE_MS);
  });
}
