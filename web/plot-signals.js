// The plot panel's added signals (pure; Node's tests run it): the run's recorded speed, the two
// compared models' disagreement and a model's mode sensitivity, each as the server sent it. The
// page computes none of them: the speed is the run's `/sim/speed` (GET /signals), the
// disagreement `multinet.predict.disagreement` at every frame (GET /scores, the numbers Compare
// and the correct-next queue rank), the sensitivity the metres `multinet.counterfactual` puts
// between the modes' 10th steps (GET /sensitivity, the timeline's lane). Each answer is
// {state, note, ...}: `ready` with the values to draw, or `none` / `computing` / `error` with
// the words the plot shows instead.

/** What each added plot is, in the core's units. */
export const SIGNAL_PLOTS = {
  speed: { title: 'speed', unit: 'm/s', about: 'as the run recorded it (/sim/speed)' },
  disagreement: {
    title: 'disagreement',
    unit: '(0–1)²',
    about: 'mean squared difference of their 20 outputs (steer, motor on 0–1)',
  },
  sensitivity: {
    title: 'sensitivity',
    unit: 'm',
    about: 'metres between its modes\u2019 10th-step positions (the largest pair)',
  },
};

/** Whether the run's signals record a speed: the speed toggle is off, saying so, where not. */
export const hasSpeed = (signals) => Boolean(signals && signals.speed && signals.speed.length);

/** The run's speed (m/s per frame), or why there is none. */
export function speedSeries(signals) {
  if (!hasSpeed(signals)) return { state: 'none', note: 'no speed recorded in this run' };
  return { state: 'ready', id: 'speed', label: 'speed', values: signals.speed, note: SIGNAL_PLOTS.speed.about };
}

/**
 * The first two compared models' disagreement at every frame from the server's /scores answer
 * (`scores.disagreement.values`), or why there is none yet: fewer than two usable models, or an
 * answer for another run, other models or other labels (a new one is on its way).
 */
export function disagreementSeries({ scores, run, chosen, predictions, labelsVersion }) {
  const usable = chosen.filter((name) => {
    const p = predictions && predictions.get(name);
    return !p || p.status !== 'error';
  });
  if (usable.length < 2) {
    return { state: 'none', note: 'tick two models in Compare (with predictions) to see where they disagree' };
  }
  const d = scores && scores.run === run ? scores.disagreement : null;
  const current = d && Array.isArray(d.values) && Array.isArray(d.models) && d.models.length === 2
    && d.models.every((m) => usable.includes(m))
    && (labelsVersion === undefined || scores.labels_version === labelsVersion);
  if (!current) return { state: 'computing', note: `waiting for the predictions of ${usable.slice(0, 2).join(' and ')}…` };
  return {
    state: 'ready', id: 'disagreement', label: `${d.models[0]} vs ${d.models[1]}`, models: d.models,
    values: d.values, note: `${d.models[0]} vs ${d.models[1]} · ${SIGNAL_PLOTS.disagreement.about}`,
  };
}

/**
 * A model's mode sensitivity per frame (`max_m` of GET /sensitivity, kept in state.sensitivity by
 * sensitivity.js), or what it is doing: computing (with the server's progress) or failed.
 */
export function sensitivitySeries(sens, run, model) {
  if (!model) return { state: 'none', note: 'tick a model in Compare to see its mode sensitivity' };
  if (!sens || sens.run !== run || sens.model !== model || sens.status === 'computing') {
    const pct = sens && sens.progress ? ` ${(100 * sens.progress).toFixed(0)} %` : '…';
    return { state: 'computing', note: `mode sensitivity of ${model}: computing${pct}` };
  }
  if (sens.status === 'error' || !sens.data || !Array.isArray(sens.data.max_m)) {
    return { state: 'error', note: `mode sensitivity of ${model}: ${sens.reason || 'the answer has no max_m'}` };
  }
  return {
    state: 'ready', id: 'sensitivity', label: `sensitivity of ${model}`, model,
    values: sens.data.max_m, note: `${model} · ${SIGNAL_PLOTS.sensitivity.about}`,
  };
}

/** The value of a series at frame i, or null where it has none (a gap in the line). */
export function valueAt(series, i) {
  const v = series && series.values ? series.values[i] : null;
  return typeof v === 'number' && Number.isFinite(v) ? v : null;
}
