// The address bar holds the run, the frame, the compared models and Compare's split, so a link
// opens the same moment with the same numbers. Frame changes replace the history entry
// (throttled: browsers limit replaceState); opening another run pushes one, so Back returns to
// the previous run. `parseQuery` and `queryFor` are pure (Node's tests run them).

import { layoutQuery } from './plot-layout.js';
import { DEFAULT_SPLIT, isSplit } from './scores.js';
import { state, subscribe } from './state.js';

const THROTTLE_MS = 250;

/**
 * What a query string asks for: {run, frame, models, split, ignored}; nonsense falls back to the
 * defaults, and `ignored` names each piece that did, so the page can say so.
 */
export function parseQuery(search) {
  const q = new URLSearchParams(search);
  const frameText = (q.get('frame') || '').trim();
  const frame = /^\d+$/.test(frameText) ? Number(frameText) : 0;
  const models = [...new Set((q.get('models') || '').split(',').map((m) => m.trim()).filter(Boolean))];
  const split = q.get('split');
  const ignored = [];
  if (frameText && !/^\d+$/.test(frameText)) ignored.push(`frame “${frameText}” (not a frame number)`);
  if (split && !isSplit(split)) ignored.push(`split “${split}” (not val, train or all)`);
  return {
    run: q.get('run') || null,
    frame,
    models,
    split: isSplit(split) ? split : DEFAULT_SPLIT,
    ignored,
  };
}

/** The query string of a selection ('' when nothing is open); the default split is left out. */
export function queryFor({ run, frame, chosen, split, plotLayout }) {
  const q = new URLSearchParams();
  if (run) {
    q.set('run', run);
    q.set('frame', String(frame));
  }
  if (chosen && chosen.length) q.set('models', chosen.join(','));
  if (split && split !== DEFAULT_SPLIT) q.set('split', split);
  for (const [k, v] of plotLayout ? layoutQuery(plotLayout) : []) q.set(k, v);
  const s = q.toString();
  return s ? `?${s}` : '';
}

export const readUrl = () => parseQuery(window.location.search);

export function installUrlState() {
  let timer = null;
  let lastRun = readUrl().run;
  const write = () => {
    timer = null;
    const url = queryFor(state) || window.location.pathname;
    if (url === window.location.search) return;
    if (state.run !== lastRun) {
      window.history.pushState(null, '', url);
      lastRun = state.run;
    } else {
      window.history.replaceState(null, '', url);
    }
  };
  subscribe(['frame', 'run', 'chosen', 'split', 'plotLayout'], () => {
    if (!timer) timer = setTimeout(write, THROTTLE_MS);
  });
}
