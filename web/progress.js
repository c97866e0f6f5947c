// Progress wherever predictions are awaited: one line per chosen model whose whole-run prediction
// the server is still computing (spinner, percent), drawn into any box that shows model lines
// (the plots, the Labels tab), not only Compare. Empty when every chosen model is ready or failed
// (a failure is said where the predictions are used, once).

import { pendingText } from './scores.js';
import { state, subscribe } from './state.js';

/** The chosen models still computing, as [name, entry]. */
export const computing = () => state.chosen
  .map((name) => [name, state.predictions.get(name)])
  .filter(([, p]) => !p || p.status === 'computing');

function render(box) {
  const waiting = state.run ? computing() : [];
  box.replaceChildren(...waiting.map(([name, p]) => {
    const div = document.createElement('div');
    div.className = 'pending';
    div.dataset.computing = name;
    div.dataset.progress = String((p && p.progress) || 0);
    div.innerHTML = '<span class="spinner" aria-hidden="true"></span>';
    div.append(pendingText(name, p));
    return div;
  }));
  box.dataset.waiting = String(waiting.length);
}

/** Keep `box` showing the predictions still awaited. */
export function showPredictionProgress(box) {
  subscribe(['predictions', 'chosen', 'run'], () => render(box));
  render(box);
}
