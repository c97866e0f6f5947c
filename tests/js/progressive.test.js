// Progressive predictions as the page keeps them (web/predictions.js): the window around the
// playhead asked for first, and a 202's window merged into the run's arrays, frame for frame.

import assert from 'node:assert/strict';
import { test } from 'node:test';

import {
  OUTPUTS, WINDOW, drawable, forecastAt, mergeWindow, valueForFrame, windowAround,
} from '../../web/predictions.js';

const offsets = Array.from({ length: 10 }, (_, k) => k + 1);
const row = (t) => Array.from({ length: OUTPUTS }, (_, k) => t * 100 + k);

test('the window is the playhead and WINDOW frames either side, inside the run', () => {
  assert.deepEqual(windowAround(500, 900), { start: 500 - WINDOW, stop: 500 + WINDOW + 1 });
  assert.deepEqual(windowAround(0, 900), { start: 0, stop: WINDOW + 1 });
  assert.deepEqual(windowAround(895, 900), { start: 895 - WINDOW, stop: 900 });
});

test('a window merges at its own frames and frames done before stay', () => {
  const entry = { status: 'computing', valid: null };
  assert.equal(drawable(entry), false);
  const first = { start: 10, stop: 13, values: [row(10), null, row(12)], stride: 1, offsets };
  assert.equal(mergeWindow(entry, first, 50), true);
  assert.equal(drawable(entry), true);
  assert.deepEqual(Array.from(entry.valid.slice(9, 14)), [0, 1, 0, 1, 0]);
  assert.equal(valueForFrame(entry, 'steer', 0, 11), 1000); // moment 10's first value, at 11
  assert.equal(forecastAt(entry, 11), null); // not done yet: not drawn
  const later = { start: 11, stop: 12, values: [row(11)], stride: 1, offsets };
  assert.equal(mergeWindow(entry, later, 50), true);
  assert.equal(entry.valid[10] + entry.valid[11] + entry.valid[12], 3);
  assert.equal(mergeWindow(entry, later, 50), false); // nothing new
});

test('a malformed window is ignored, never drawn one frame off', () => {
  const entry = { status: 'computing', valid: null };
  assert.equal(mergeWindow(entry, { start: 0, values: [row(0)], offsets: [1, 2] }, 10), false);
  assert.equal(mergeWindow(entry, null, 10), false);
  assert.equal(entry.valid, null);
});
