// The plot panel's layout in the address (pure; Node's tests run it): which plots are shown
// (steer and motor always; each model's error, the run's speed, the two models' disagreement and
// a model's mode sensitivity when added), which predicted steps each model draws (1 to 10; step 1
// by default), whether y fits the visible values, and which series are hidden (`truth`,
// `model@step`, `speed`, `disagreement`, `sensitivity`).
// `plots=steer,motor,error,speed&steps=1,10&fit=1&hide=truth`.

export const PANELS = ['steer', 'motor', 'error', 'speed', 'disagreement', 'sensitivity'];
const FIXED = ['steer', 'motor'];
export const DEFAULT_LAYOUT = { panels: [...FIXED], steps: [1], fit: false, hide: [] };

const list = (text) => [...new Set(String(text || '').split(',').map((s) => s.trim()).filter(Boolean))];

/** The layout a query asks for; anything unknown is left out (the defaults stand). */
export function parseLayout(search) {
  const q = new URLSearchParams(search);
  const panels = [...FIXED, ...list(q.get('plots')).filter((p) => PANELS.includes(p) && !FIXED.includes(p))];
  const steps = list(q.get('steps')).filter((s) => /^\d+$/.test(s)).map(Number).filter((s) => s >= 1 && s <= 10);
  const hide = list(q.get('hide')).filter((h) => /^[A-Za-z0-9][A-Za-z0-9_.-]*(@\d+)?$/.test(h)).slice(0, 40);
  return { panels, steps: steps.length ? steps.sort((a, b) => a - b) : [1], fit: q.get('fit') === '1', hide };
}

/** The layout's query pairs, defaults left out, for url-state.js to add. */
export function layoutQuery(layout) {
  const out = [];
  const extra = layout.panels.filter((p) => !FIXED.includes(p));
  if (extra.length) out.push(['plots', layout.panels.join(',')]);
  if (layout.steps.length !== 1 || layout.steps[0] !== 1) out.push(['steps', layout.steps.join(',')]);
  if (layout.fit) out.push(['fit', '1']);
  if (layout.hide.length) out.push(['hide', layout.hide.join(',')]);
  return out;
}

/** The y range that fits `values` (a small margin; a flat line gets a little height). */
export function fitRange(values, fallback = [0, 1]) {
  let lo = Infinity;
  let hi = -Infinity;
  for (const v of values) {
    if (v === null || !Number.isFinite(v)) continue;
    if (v < lo) lo = v;
    if (v > hi) hi = v;
  }
  if (lo > hi) return fallback;
  const pad = Math.max((hi - lo) * 0.08, 1e-3);
  return [lo - pad, hi + pad];
}
