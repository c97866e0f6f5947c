// The paper's modes and the colours the page gives them (the same in bands, plots and tables).

export const MODE_COLORS = {
  direct: '#3f7fe0',
  follow: '#2fa36b',
  furtive: '#e0932b',
};
export const OPERATION_COLORS = {
  expert: '#c9ced6',
  autonomous: '#8fb3e8',
  correctional: '#e5484d',
};
export const MODEL_COLORS = ['#d6336c', '#7048e8', '#0c8599', '#e8590c', '#5c940d', '#862e9c'];
export const GROUND_TRUTH_COLOR = '#1b1f24';
export const FALLBACK_COLOR = '#888888';

export const modeColor = (name) => MODE_COLORS[name] || FALLBACK_COLOR;
export const operationColor = (name) => OPERATION_COLORS[name] || FALLBACK_COLOR;

/** A colour per compared model, stable for the order the user chose them in. */
export const modelColor = (chosen, name) =>
  MODEL_COLORS[Math.max(0, chosen.indexOf(name)) % MODEL_COLORS.length];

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
