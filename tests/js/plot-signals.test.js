// The plot panel's added signals (web/plot-signals.js): each is the server's series as sent, or
// says why it has none (no speed recorded, one model, still computing, another run's answer).

import assert from 'node:assert/strict';
import { test } from 'node:test';

import {
  SIGNAL_PLOTS, disagreementSeries, hasSpeed, sensitivitySeries, speedSeries, valueAt,
} from '../../web/plot-signals.js';

const ready = (status = 'ready') => ({ status });

test('speed is the run\'s own, in m/s; a run without one says so', () => {
  const signals = { speed: Float32Array.from([0, 1.5, 2.25]) };
  const s = speedSeries(signals);
  assert.equal(s.state, 'ready');
  assert.equal(valueAt(s, 2), 2.25);
  assert.equal(SIGNAL_PLOTS.speed.unit, 'm/s');
  assert.equal(hasSpeed({ speed: null }), false);
  assert.deepEqual(speedSeries({ speed: null }), { state: 'none', note: 'no speed recorded in this run' });
});

test('disagreement is the server\'s values for the first two models, never recomputed', () => {
  const predictions = new Map([['a', ready()], ['b', ready()]]);
  const scores = { run: 'r', labels_version: 3, disagreement: { models: ['a', 'b'], top: [], values: [null, 0.5, 0.25] } };
  const d = disagreementSeries({ scores, run: 'r', chosen: ['a', 'b'], predictions, labelsVersion: 3 });
  assert.equal(d.state, 'ready');
  assert.equal(d.values, scores.disagreement.values); // the very array the server sent
  assert.equal(valueAt(d, 0), null);
  assert.equal(valueAt(d, 1), 0.5);
  assert.equal(d.label, 'a vs b');
});

test('disagreement waits for a current answer and needs two usable models', () => {
  const predictions = new Map([['a', ready()], ['b', ready('computing')]]);
  const scores = { run: 'r', labels_version: 3, disagreement: { models: ['a', 'b'], top: [], values: [0.1] } };
  const args = { scores, run: 'r', chosen: ['a', 'b'], predictions, labelsVersion: 3 };
  assert.equal(disagreementSeries({ ...args, run: 'other' }).state, 'computing');
  assert.equal(disagreementSeries({ ...args, labelsVersion: 4 }).state, 'computing'); // a label edit
  assert.equal(disagreementSeries({ ...args, chosen: ['a', 'c'] }).state, 'computing'); // other models
  assert.equal(disagreementSeries({ ...args, chosen: ['a'] }).state, 'none');
  const failed = new Map([['a', ready()], ['b', ready('error')]]);
  assert.equal(disagreementSeries({ ...args, predictions: failed }).state, 'none');
});

test('sensitivity is the shared answer of the first model: computing, failed or ready', () => {
  assert.equal(sensitivitySeries(null, 'r', null).state, 'none');
  const computing = sensitivitySeries({ run: 'r', model: 'm', status: 'computing', progress: 0.42 }, 'r', 'm');
  assert.deepEqual(computing, { state: 'computing', note: 'mode sensitivity of m: computing 42 %' });
  assert.equal(sensitivitySeries({ run: 'r', model: 'other', status: 'ready', data: { max_m: [1] } }, 'r', 'm').state, 'computing');
  const failed = sensitivitySeries({ run: 'r', model: 'm', status: 'error', reason: 'no modes' }, 'r', 'm');
  assert.equal(failed.state, 'error');
  assert.match(failed.note, /no modes/);
  const s = sensitivitySeries({ run: 'r', model: 'm', status: 'ready', data: { max_m: [0.5, null] } }, 'r', 'm');
  assert.equal(s.state, 'ready');
  assert.equal(valueAt(s, 0), 0.5);
  assert.equal(valueAt(s, 1), null);
  assert.equal(SIGNAL_PLOTS.sensitivity.unit, 'm');
});
