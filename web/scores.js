// What the Compare tab shows of the server's `/scores` answer: the per-mode table, the worst
// moments (each naming its model), the disagreement ranking, the split on offer. The page does no
// loss, error, alignment or disagreement arithmetic: the numbers are the server's, which are
// `multinet-view evaluate`'s. Pure (no DOM), so Node's test runner checks it.

export const SPLITS = [
  { value: 'val', label: 'validation' },
  { value: 'train', label: 'train' },
  { value: 'all', label: 'all' },
];
export const DEFAULT_SPLIT = 'val';

export const isSplit = (s) => SPLITS.some((x) => x.value === s);
export const splitLabel = (s) => (SPLITS.find((x) => x.value === s) || { label: s }).label;

/** A loss as the table prints it; null (a split with no moments) is a dash, never NaN. */
export const fmtLoss = (v) => (typeof v === 'number' && Number.isFinite(v) ? v.toFixed(4) : '–');
/** A small positive number (an error, a disagreement score) with 3 significant digits. */
export const fmtScore = (v) => {
  if (typeof v !== 'number' || !Number.isFinite(v)) return '–';
  return v !== 0 && Math.abs(v) < 1e-3 ? v.toExponential(2) : v.toFixed(4);
};
export const fmtDelta = (v) => (typeof v === 'number' && Number.isFinite(v) ? v.toFixed(1) : '–');

/**
 * What to ask /scores for: the ticked models whose whole-run predictions are ready (a failed
 * one is left out, so the others are still scored), once every ticked model has settled; `key`
 * changes exactly when the answer would (run, models, split, labels version). null: ask nothing.
 */
export function scoresRequest(run, chosen, predictions, split) {
  const entries = chosen.map((name) => ({ name, p: predictions.get(name) }));
  const done = entries.every(({ p }) => p && (p.status === 'ready' || p.status === 'error'));
  const ready = entries.filter(({ p }) => p && p.status === 'ready');
  if (!run || !done || !ready.length) return null;
  const models = ready.map(({ name }) => name);
  return { models, key: JSON.stringify([run, models, split, ready.map(({ p }) => p.labelsVersion)]) };
}

/** The models of an answer in the order the user chose them (the answer's order otherwise). */
function orderedModels(scores, order) {
  const present = Object.keys((scores && scores.models) || {});
  const first = (order || []).filter((n) => present.includes(n));
  return [...first, ...present.filter((n) => !first.includes(n))];
}

/**
 * The table: columns (one per model, with the server's colour) and rows (the run's modes, then
 * `all`), each cell the server's loss with its steer, motor and count; the ΔLoss % column when the
 * server sent it.
 */
export function scoreTable(scores, order = []) {
  const names = orderedModels(scores, order);
  const columns = names.map((name) => ({ name, kind: scores.models[name].kind, color: scores.models[name].color }));
  const delta = scores.delta_loss_percent || null;
  const rows = [...(scores.modes || []), 'all'].map((mode) => {
    const cells = names.map((model) => {
      const l = (scores.models[model].losses || {})[mode] || { loss: null, steer: null, motor: null, n: 0 };
      return {
        model,
        loss: l.loss,
        text: fmtLoss(l.loss),
        title: `steer ${fmtLoss(l.steer)} · motor ${fmtLoss(l.motor)} · ${l.n} moments`,
        n: l.n,
      };
    });
    const row = { mode, n: cells.length ? cells[0].n : 0, cells, delta: null };
    if (delta) row.delta = { value: delta[mode] ?? null, text: fmtDelta(delta[mode]) };
    return row;
  });
  return { columns, rows, hasDelta: Boolean(delta), note: emptyNote(scores) };
}

/**
 * Why the table lacks numbers for this split, in words, one line each: the server's note on the
 * whole run first, then each model's (null when every model has moments).
 */
export function emptyNote(scores) {
  const notes = [scores.note, ...Object.values(scores.models || {}).map((m) => m.note)].filter(Boolean);
  if (notes.length) return [...new Set(notes)].join('\n');
  const empty = Object.values(scores.models || {}).some((m) => ((m.losses || {}).all || {}).n === 0);
  return empty ? `this run has no ${splitLabel(scores.split)} moments` : null;
}

/** Every model's worst moments in one ranking, largest error first, each naming its model. */
export function worstMoments(scores, order = []) {
  const out = [];
  for (const name of orderedModels(scores, order)) {
    for (const w of scores.models[name].worst || []) out.push({ frame: w.frame, error: w.error, model: w.model || name });
  }
  return out.sort((a, b) => b.error - a.error || a.frame - b.frame);
}

/** The server's disagreement ranking: {models: [a, b], top: [{frame, score}]}, or null. */
export function disagreementMoments(scores) {
  const d = scores && scores.disagreement;
  if (!d || !Array.isArray(d.top) || !d.top.length) return null;
  return { models: d.models, top: d.top };
}

/** What the status line says after a jump (1-based place in the ranking). */
export function jumpText(which, index, list) {
  const item = list[index];
  if (which === 'worst') {
    return `worst moment ${index + 1} of ${list.length}: frame ${item.frame}, ${item.model} (error ${fmtScore(item.error)})`;
  }
  return `largest disagreement ${index + 1} of ${list.length}: frame ${item.frame} (score ${fmtScore(item.score)})`;
}

/** The Compare status line of a model whose whole-run prediction is computing or failed. */
export function pendingText(name, entry) {
  if (entry && entry.status === 'error') return `${name}: ${entry.reason}`;
  return `${name}: computing predictions ${Math.round(100 * ((entry && entry.progress) || 0))}%`;
}
