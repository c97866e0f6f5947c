// The address bar's state (web/url-state.js): a link names the run, frame, models and split, and
// reading it back gives the same selection; nonsense falls back to the defaults.

import assert from 'node:assert/strict';
import { test } from 'node:test';

import { parseQuery, queryFor } from '../../web/url-state.js';

test('a selection survives the round trip through the address', () => {
  const sel = { run: 'sidewalk 000/é', frame: 57, chosen: ['multinet_s0', 'mtl_s0'], split: 'train' };
  const q = queryFor(sel);
  assert.deepEqual(parseQuery(q), { run: sel.run, frame: 57, models: sel.chosen, split: 'train', ignored: [] });
});

test('the default split and an empty selection stay out of the address', () => {
  assert.equal(queryFor({ run: 'r', frame: 0, chosen: [], split: 'val' }), '?run=r&frame=0');
  assert.equal(queryFor({ run: null, frame: 5, chosen: [], split: 'val' }), '');
  assert.equal(queryFor({ run: null, frame: 0, chosen: ['a'], split: 'all' }), '?models=a&split=all');
});

test('nonsense in the address falls back to the defaults, and each piece ignored is named', () => {
  assert.deepEqual(parseQuery('?frame=abc&split=test&models=,a,,a,b'), {
    run: null, frame: 0, models: ['a', 'b'], split: 'val',
    ignored: ['frame “abc” (not a frame number)', 'split “test” (not val, train or all)'],
  });
  assert.equal(parseQuery('?frame=-4').frame, 0);
  assert.deepEqual(parseQuery('?frame=-4').ignored, ['frame “-4” (not a frame number)']);
  assert.equal(parseQuery('?frame=2.5').frame, 0);
  assert.equal(parseQuery('').split, 'val');
  assert.deepEqual(parseQuery('?run=r&frame=12').ignored, []);
});
