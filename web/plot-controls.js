// The plot panel's controls above the plots (plots.js draws): the toggles that add a plot (the
// error plot, the run's speed where it records one, the two models' disagreement, a model's mode
// sensitivity) and the row of series chips, each hiding or showing one series. Both only change
// `state.plotLayout`, which url-state.js keeps in the address.

import { counterfactualModel } from './counterfactual.js';
import { groundTruthColor, markerColor, modelColor } from './modes.js';
import { hasSpeed } from './plot-signals.js';
import { state, update } from './state.js';

// the toggles above the plots that add one (speed: only where the run records it)
const ADDABLE = [
  { key: 'error', text: 'error plot', title: "a plot of each model's error at every moment (the server's)" },
  { key: 'speed', text: 'speed', title: "the car's recorded speed (m/s)", none: 'no speed recorded' },
  { key: 'disagreement', text: 'disagreement', title: "the first two ticked models' disagreement at every moment (the server's, as Compare ranks it)" },
  { key: 'sensitivity', text: 'sensitivity', title: "the first ticked model's mode sensitivity (metres between its modes' 10th steps; the timeline's lane)" },
];

/** Change the layout (kept in the address by url-state.js). */
export function setLayout(patch) {
  update({ plotLayout: { ...state.plotLayout, ...patch } });
}

/** The row of series above the plots: each a toggle (hidden ones struck through). */
export function renderSeries(box) {
  const layout = state.plotLayout;
  const chip = (id, text, color) => {
    const b = document.createElement('button');
    b.type = 'button';
    b.className = 'series-chip';
    b.dataset.series = id;
    const off = layout.hide.includes(id);
    b.dataset.hidden = String(off);
    b.title = off ? 'show this series' : 'hide this series';
    const sw = document.createElement('i');
    sw.className = 'swatch';
    sw.style.background = color;
    b.append(sw, text);
    b.addEventListener('click', () => setLayout({ hide: off ? layout.hide.filter((h) => h !== id) : [...layout.hide, id] }));
    return b;
  };
  const chips = [chip('truth', 'ground truth', groundTruthColor())];
  for (const name of state.chosen) {
    for (const step of layout.steps) chips.push(chip(`${name}@${step}`, `${name}${layout.steps.length > 1 || step !== 1 ? ` step ${step}` : ''}`, modelColor(name)));
  }
  // the added plots' one series each, named as the plot draws it
  const shown = shownPanels();
  if (shown.includes('speed')) chips.push(chip('speed', 'speed', groundTruthColor()));
  if (shown.includes('disagreement') && state.chosen.length >= 2) {
    chips.push(chip('disagreement', `${state.chosen[0]} vs ${state.chosen[1]}`, markerColor('disagree')));
  }
  const model = counterfactualModel();
  if (shown.includes('sensitivity') && model) chips.push(chip('sensitivity', `sensitivity of ${model}`, modelColor(model)));
  box.replaceChildren(...chips);
}

/** The layout's plots this run can show: all of them, but speed only where it is recorded. */
export function shownPanels() {
  const speed = !state.signals || hasSpeed(state.signals);
  return state.plotLayout.panels.filter((key) => key !== 'speed' || speed);
}

/** The toggles that add a plot: checked while it is shown; speed off, saying why, without one. */
export function addToggles() {
  return ADDABLE.map((a) => {
    const box = document.createElement('label');
    box.className = 'inline';
    box.title = a.title;
    const input = document.createElement('input');
    input.type = 'checkbox';
    input.dataset.plotPanel = a.key;
    const text = document.createElement('span');
    text.textContent = a.text;
    box.append(input, ' ', text);
    input.addEventListener('change', () => {
      const have = state.plotLayout.panels;
      setLayout({ panels: input.checked ? [...new Set([...have, a.key])] : have.filter((p) => p !== a.key) });
    });
    const sync = () => {
      const missing = Boolean(a.none && state.signals && !hasSpeed(state.signals));
      input.disabled = missing;
      input.checked = !missing && state.plotLayout.panels.includes(a.key);
      text.textContent = missing ? a.none : a.text;
      box.dataset.unavailable = String(missing);
    };
    return { box, sync };
  });
}
