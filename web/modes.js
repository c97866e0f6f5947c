// The paper's modes and the colours the page gives them: the holder of the one palette the server
// sends (`GET /api/v1/palette`, viewer/palette.py) and of each model's `color` from `/models`, so
// a series has one colour on the page, in Rerun and in viser. The values below are only what the
// page shows before the palette arrives (or when the server cannot send it).
// Pure: no DOM here except `paletteCss`, which returns the CSS variables for the caller to set.

const FALLBACK = {
  ground_truth: '#0ca678',
  models: ['#d6336c', '#7048e8', '#f08c00', '#1c7ed6', '#862e9c', '#c92a2a'],
  behavioral: { direct: '#3f7fe0', follow: '#2fa36b', furtive: '#e0932b' },
  operation: { expert: '#c9ced6', autonomous: '#8fb3e8', correctional: '#e5484d' },
  fallback: '#888888',
  excluded: '#1b1f24',
  saliency: '#ff2a00',
  markers: { review: '#5f7a99', worst: '#c92a2a', disagree: '#7048e8', health: '#e0932b', cue: '#1b1f24' },
};

const HEX = /^#[0-9a-fA-F]{6}$/;

export class PaletteError extends Error {
  constructor(message) {
    super(message);
    this.name = 'PaletteError';
  }
}

let palette = structuredClone(FALLBACK);
let fromServer = false;
const serverModelColors = new Map(); // model name -> the `color` /models gave it
let knownModels = []; // every name /models listed (the rule's sorted names)

const colour = (value, where) => {
  if (typeof value !== 'string' || !HEX.test(value)) {
    throw new PaletteError(`the palette's ${where} is not a #rrggbb colour: ${JSON.stringify(value)}`);
  }
  return value;
};

const colourMap = (obj, where) => {
  if (!obj || typeof obj !== 'object' || Array.isArray(obj)) throw new PaletteError(`the palette lacks ${where}`);
  return Object.fromEntries(Object.entries(obj).map(([k, v]) => [k, colour(v, `${where}.${k}`)]));
};

/** Take the palette the server sent (checked whole: a bad one leaves the current one in place). */
export function setPalette(p) {
  if (!p || typeof p !== 'object') throw new PaletteError('the palette is not an object');
  if (!Array.isArray(p.models) || !p.models.length) throw new PaletteError('the palette has no model colours');
  const next = {
    ground_truth: colour(p.ground_truth, 'ground_truth'),
    models: p.models.map((c, i) => colour(c, `models[${i}]`)),
    behavioral: colourMap(p.behavioral, 'behavioral'),
    operation: colourMap(p.operation, 'operation'),
    fallback: colour(p.fallback, 'fallback'),
    // a server from before exclusions sends none: keep the page's own
    excluded: p.excluded === undefined ? FALLBACK.excluded : colour(p.excluded, 'excluded'),
    saliency: p.saliency === undefined ? FALLBACK.saliency : colour(p.saliency, 'saliency'),
    markers: p.markers === undefined ? structuredClone(FALLBACK.markers) : colourMap(p.markers, 'markers'),
  };
  palette = next;
  fromServer = true;
  return palette;
}

/** Take each model's `color` from a /models answer; models without one use the palette's rule. */
export function setModelColors(models) {
  serverModelColors.clear();
  knownModels = [];
  for (const m of models || []) {
    if (!m || typeof m.name !== 'string') continue;
    knownModels.push(m.name);
    if (typeof m.color === 'string' && HEX.test(m.color)) serverModelColors.set(m.name, m.color);
  }
}

/** Back to the page's own colours (tests, and a workspace switch). */
export function resetPalette() {
  palette = structuredClone(FALLBACK);
  fromServer = false;
  serverModelColors.clear();
  knownModels = [];
}

export const paletteFromServer = () => fromServer;
export const groundTruthColor = () => palette.ground_truth;
export const fallbackColor = () => palette.fallback;
export const excludedColor = () => palette.excluded;
export const saliencyColor = () => palette.saliency;
export const markerColor = (lane) => palette.markers[lane] || palette.fallback;
export const modeColor = (name) => palette.behavioral[name] || palette.fallback;
export const operationColor = (name) => palette.operation[name] || palette.fallback;

/**
 * A model's colour: the one the server gave it in /models. Before that answer, the server's own
 * rule (its place among the sorted names of the models the page knows), so it does not change
 * colour when the answer arrives.
 */
export function modelColor(name, known = knownModels) {
  const given = serverModelColors.get(name);
  if (given) return given;
  const sorted = [...new Set([...known, name])].sort();
  return palette.models[sorted.indexOf(name) % palette.models.length];
}

/** The CSS custom properties of the palette (style.css draws swatches with them). */
export function paletteCss() {
  const vars = { '--ground-truth': palette.ground_truth, '--excluded': palette.excluded };
  for (const [k, v] of Object.entries(palette.behavioral)) vars[`--${k}`] = v;
  for (const [k, v] of Object.entries(palette.operation)) vars[`--op-${k}`] = v;
  return vars;
}

/** Run-length segments [{start, stop, value}] of an array of small integers. */
export function toSegments(values) {
  const out = [];
  let start = 0;
  for (let i = 1; i <= values.length; i += 1) {
    if (i === values.length || values[i] !== values[start]) {
      out.push({ start, stop: i, value: values[start] });
      start = i;
    }
  }
  return out;
}
