// The Compare tab's formatting and rankings of the server's /scores answer (web/scores.js): the
// numbers shown are the server's, rounded for display; empty splits say why; every worst moment
// names its model.

import assert from 'node:assert/strict';
import { test } from 'node:test';

import {
  DEFAULT_SPLIT, disagreementMoments, emptyNote, fmtDelta, fmtLoss, fmtScore, isSplit, jumpText,
  pendingText, scoreTable, scoresRequest, splitLabel, worstMoments,
} from '../../web/scores.js';

const loss = (l, n) => ({ loss: l, steer: l * 0.8, motor: l * 1.2, n });
const SCORES = {
  status: 'ready', run: 'r', split: 'val', labels_version: 0, modes: ['direct', 'follow', 'furtive'],
  models: {
    mtl_s0: {
      kind: 'mtl', color: '#7048e8',
      losses: { direct: loss(0.02, 10), follow: loss(0.03, 11), furtive: loss(null, 0), all: loss(0.025, 21) },
      worst: [{ frame: 40, error: 0.5, model: 'mtl_s0' }, { frame: 90, error: 0.1, model: 'mtl_s0' }],
    },
    multinet_s0: {
      kind: 'multinet', color: '#d6336c',
      losses: { direct: loss(0.01, 10), follow: loss(0.015, 11), furtive: loss(null, 0), all: loss(0.0125, 21) },
      worst: [{ frame: 60, error: 0.3, model: 'multinet_s0' }],
    },
  },
  delta_loss_percent: { direct: 100, follow: 100, furtive: null, all: 100 },
  disagreement: { models: ['multinet_s0', 'mtl_s0'], top: [{ frame: 12, score: 0.25 }, { frame: 70, score: 0.125 }] },
};

test('formats losses to 4 places, ΔLoss to 1, and null as a dash (never NaN)', () => {
  assert.equal(fmtLoss(0.0123456), '0.0123');
  assert.equal(fmtLoss(null), '–');
  assert.equal(fmtLoss(Number.NaN), '–');
  assert.equal(fmtLoss(undefined), '–');
  assert.equal(fmtDelta(12.345), '12.3');
  assert.equal(fmtDelta(null), '–');
  assert.equal(fmtScore(0.000012345), '1.23e-5');
  assert.equal(fmtScore(0.25), '0.2500');
  assert.equal(fmtScore(0), '0.0000');
  assert.equal(fmtScore(null), '–');
});

test('the table has the run\'s modes then all, the models in the order ticked, the server\'s numbers', () => {
  const t = scoreTable(SCORES, ['multinet_s0', 'mtl_s0']);
  assert.deepEqual(t.columns.map((c) => c.name), ['multinet_s0', 'mtl_s0']);
  assert.deepEqual(t.columns.map((c) => c.color), ['#d6336c', '#7048e8']);
  assert.deepEqual(t.rows.map((r) => r.mode), ['direct', 'follow', 'furtive', 'all']);
  const direct = t.rows[0];
  assert.deepEqual(direct.cells.map((c) => c.loss), [0.01, 0.02]); // exact, not recomputed
  assert.deepEqual(direct.cells.map((c) => c.text), ['0.0100', '0.0200']);
  assert.match(direct.cells[0].title, /steer 0\.0080 · motor 0\.0120 · 10 moments/);
  assert.equal(direct.delta.text, '100.0');
  const furtive = t.rows[2];
  assert.deepEqual(furtive.cells.map((c) => c.text), ['–', '–']);
  assert.equal(furtive.n, 0);
  assert.equal(furtive.delta.text, '–');
  assert.equal(t.hasDelta, true);
  assert.equal(t.note, null);
});

test('without ΔLoss from the server there is no ΔLoss column', () => {
  const t = scoreTable({ ...SCORES, delta_loss_percent: null }, []);
  assert.equal(t.hasDelta, false);
  assert.ok(t.rows.every((r) => r.delta === null));
  assert.deepEqual(t.columns.map((c) => c.name), ['mtl_s0', 'multinet_s0']); // the answer's order
});

test('an empty split says why: the server\'s note, or the split by name', () => {
  const empty = {
    ...SCORES, split: 'train', delta_loss_percent: null,
    models: { a: { kind: 'mtl', losses: { all: loss(null, 0) }, worst: [] } },
  };
  assert.equal(emptyNote(empty), 'this run has no train moments');
  assert.equal(emptyNote({ ...empty, note: 'the run is shorter than one split segment' }),
    'the run is shorter than one split segment');
  const twice = { ...empty, note: 'no train moments', models: { a: { note: 'a needs t+10' }, b: { note: 'a needs t+10' } } };
  assert.equal(emptyNote(twice), 'no train moments\na needs t+10');
  assert.equal(scoreTable(empty).note, 'this run has no train moments');
});

test('the worst moments of all models in one ranking, each naming its model', () => {
  const w = worstMoments(SCORES, ['multinet_s0', 'mtl_s0']);
  assert.deepEqual(w.map((x) => [x.frame, x.model]), [[40, 'mtl_s0'], [60, 'multinet_s0'], [90, 'mtl_s0']]);
  assert.equal(jumpText('worst', 1, w), 'worst moment 2 of 3: frame 60, multinet_s0 (error 0.3000)');
});

test('the disagreement ranking is the server\'s', () => {
  const d = disagreementMoments(SCORES);
  assert.deepEqual(d.models, ['multinet_s0', 'mtl_s0']);
  assert.deepEqual(d.top.map((x) => x.frame), [12, 70]);
  assert.equal(jumpText('disagree', 0, d.top), 'largest disagreement 1 of 2: frame 12 (score 0.2500)');
  assert.equal(disagreementMoments({ ...SCORES, disagreement: null }), null);
  assert.equal(disagreementMoments({ ...SCORES, disagreement: { models: ['a', 'b'], top: [] } }), null);
});

test('splits on offer, validation first and by default', () => {
  assert.equal(DEFAULT_SPLIT, 'val');
  assert.ok(isSplit('train') && isSplit('all') && isSplit('val'));
  assert.ok(!isSplit('test') && !isSplit(null));
  assert.equal(splitLabel('val'), 'validation');
});

test('a failed prediction shows its reason; a computing one its progress', () => {
  assert.equal(pendingText('m', { status: 'error', reason: 'model m lacks mode furtive' }),
    'm: model m lacks mode furtive');
  assert.equal(pendingText('m', { status: 'computing', progress: 0.426 }), 'm: computing predictions 43%');
  assert.equal(pendingText('m', undefined), 'm: computing predictions 0%');
});

test('scores are asked once every ticked model has settled, without the failed ones', () => {
  const ready = (v) => ({ status: 'ready', labelsVersion: v });
  const preds = new Map([['a', ready(1)], ['b', { status: 'computing', progress: 0.5 }]]);
  assert.equal(scoresRequest('r', ['a', 'b'], preds, 'val'), null); // b still computing
  preds.set('b', { status: 'error', reason: 'no direct' });
  const req = scoresRequest('r', ['a', 'b'], preds, 'val');
  assert.deepEqual(req.models, ['a']);
  assert.notEqual(scoresRequest('r', ['a', 'b'], preds, 'train').key, req.key);
  assert.equal(scoresRequest('r', ['a', 'b'], preds, 'val').key, req.key);
  preds.set('a', ready(2)); // a label edit: new numbers
  assert.notEqual(scoresRequest('r', ['a', 'b'], preds, 'val').key, req.key);
  preds.set('a', { status: 'error', reason: 'x' });
  assert.equal(scoresRequest('r', ['a', 'b'], preds, 'val'), null); // nothing to score
  assert.equal(scoresRequest(null, ['a'], new Map([['a', ready(1)]]), 'val'), null);
  assert.equal(scoresRequest('r', ['a'], new Map(), 'val'), null); // not even asked yet
});
