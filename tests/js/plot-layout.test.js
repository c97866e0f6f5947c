// The plot panel's layout in the address (web/plot-layout.js): read back as written, defaults
// left out, nonsense dropped.

import assert from 'node:assert/strict';
import { test } from 'node:test';

import { DEFAULT_LAYOUT, fitRange, layoutQuery, parseLayout } from '../../web/plot-layout.js';

test('a layout survives the address', () => {
  const layout = { panels: ['steer', 'motor', 'error'], steps: [1, 10], fit: true, hide: ['truth', 'mtl_s0@1'] };
  const q = new URLSearchParams(layoutQuery(layout)).toString();
  assert.deepEqual(parseLayout(`?${q}`), layout);
});

test('the added signals survive the address, in the order they were added', () => {
  const layout = { panels: ['steer', 'motor', 'sensitivity', 'speed', 'disagreement'], steps: [1], fit: false, hide: ['speed'] };
  const q = new URLSearchParams(layoutQuery(layout)).toString();
  assert.equal(q, 'plots=steer%2Cmotor%2Csensitivity%2Cspeed%2Cdisagreement&hide=speed');
  assert.deepEqual(parseLayout(`?${q}`), layout);
});

test('the default layout writes nothing and nonsense is dropped', () => {
  assert.deepEqual(layoutQuery(DEFAULT_LAYOUT), []);
  assert.deepEqual(parseLayout('?plots=rm,error&steps=0,11,x,3&hide=../x'),
    { panels: ['steer', 'motor', 'error'], steps: [3], fit: false, hide: [] });
});

test('y fits the visible values with a margin; nothing visible keeps the fallback', () => {
  const [lo, hi] = fitRange([0.50, 0.51, null, NaN]);
  assert.ok(lo < 0.5 && lo > 0.49 && hi > 0.51 && hi < 0.52);
  assert.deepEqual(fitRange([null]), [0, 1]);
});
