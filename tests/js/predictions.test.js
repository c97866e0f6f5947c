// Alignment as the page uses it (web/predictions.js): value k of moment t is placed at frame
// t + offsets[k], the offsets the server sent; the page never assumes stride 1.

import assert from 'node:assert/strict';
import { test } from 'node:test';

import {
  OUTPUTS, PredictionsError, forecastAt, packPredictions, predictionAt, valueForFrame,
} from '../../web/predictions.js';

/** A server answer for n frames, stride `stride`: moment t's value k is t*100 + k (steer), +50 motor. */
function answer(n, stride, missing = []) {
  const offsets = Array.from({ length: 10 }, (_, k) => (k + 1) * stride);
  const values = Array.from({ length: n }, (_, t) => (missing.includes(t) ? null
    : [...Array.from({ length: 10 }, (_, k) => t * 100 + k), ...Array.from({ length: 10 }, (_, k) => t * 100 + 50 + k)]));
  const error = values.map((row, t) => (row && t + 10 * stride < n ? t / 1000 : null));
  const split = values.map((row, t) => (row ? (t < n / 2 ? 'train' : 'val') : null));
  return { status: 'ready', frames: n, labels_version: 3, stride, offsets, values, error, split };
}

test('packs the rows and keeps what the server said', () => {
  const p = packPredictions(answer(40, 2, [0]));
  assert.equal(p.values.length, 40 * OUTPUTS);
  assert.equal(p.valid[0], 0);
  assert.equal(p.valid[1], 1);
  assert.equal(p.stride, 2);
  assert.deepEqual(Array.from(p.offsets), [2, 4, 6, 8, 10, 12, 14, 16, 18, 20]);
  assert.ok(Number.isNaN(p.error[0]));
  assert.equal(p.error[5], 0.005);
  assert.ok(Number.isNaN(p.error[39])); // no target frame
  assert.equal(p.split[0], null);
  assert.equal(p.split[30], 'val');
  assert.equal(p.labelsVersion, 3);
});

test('a moment\'s forecast sits on the frames the offsets name', () => {
  const p = packPredictions(answer(60, 3));
  const fc = forecastAt(p, 7);
  assert.deepEqual(fc.frames, [10, 13, 16, 19, 22, 25, 28, 31, 34, 37]);
  assert.equal(fc.steer[0], 700);
  assert.equal(fc.motor[9], 759);
  assert.equal(forecastAt(p, 60), null);
  assert.equal(forecastAt(p, -1), null);
});

test('the value drawn at a frame for step k is the one that moment frame - offsets[k] predicts', () => {
  const p = packPredictions(answer(60, 2));
  // frame 20, first step: the moment at 18 predicts frame 20 with its step 0
  assert.equal(valueForFrame(p, 'steer', 0, 20), 1800);
  // frame 20, tenth step: the moment at 0 (offset 20)
  assert.equal(valueForFrame(p, 'motor', 9, 20), 59);
  // nothing predicts frame 1 with step 0 at stride 2 (moment -1)
  assert.equal(valueForFrame(p, 'steer', 0, 1), null);
});

test('frames without a moment have no forecast', () => {
  const p = packPredictions(answer(30, 1, [4]));
  assert.equal(predictionAt(p, 4), null);
  assert.equal(valueForFrame(p, 'steer', 0, 5), null);
  assert.equal(valueForFrame(p, 'steer', 0, 6), 500);
});

test('an answer the page cannot place is refused, not drawn off by a frame', () => {
  const bad = answer(10, 1);
  assert.throws(() => packPredictions({ ...bad, offsets: undefined }), PredictionsError);
  assert.throws(() => packPredictions({ ...bad, offsets: [1, 2, 3] }), PredictionsError);
  assert.throws(() => packPredictions({ ...bad, offsets: bad.offsets.map((o) => o + 0.5) }), PredictionsError);
  assert.throws(() => packPredictions({ ...bad, values: [[1, 2, 3]] }), PredictionsError);
  assert.throws(() => packPredictions(null), PredictionsError);
});
