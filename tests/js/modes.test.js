// The page's palette holder (web/modes.js): the server's palette and model colours win, the
// page's own colours only fill in before they arrive, and a malformed palette changes nothing.

import assert from 'node:assert/strict';
import { beforeEach, test } from 'node:test';

import {
  PaletteError, excludedColor, groundTruthColor, modeColor, modelColor, operationColor, paletteCss,
  paletteFromServer, resetPalette, setModelColors, setPalette, toSegments,
} from '../../web/modes.js';

const SERVER = {
  ground_truth: '#112233',
  models: ['#aa0000', '#00aa00', '#0000aa'],
  behavioral: { direct: '#010101', follow: '#020202', furtive: '#030303' },
  operation: { expert: '#040404', autonomous: '#050505', correctional: '#060606' },
  fallback: '#070707',
};

beforeEach(resetPalette);

test('the server palette replaces the fallback colours', () => {
  assert.equal(paletteFromServer(), false);
  const before = groundTruthColor();
  setPalette(SERVER);
  assert.equal(paletteFromServer(), true);
  assert.notEqual(before, '#112233');
  assert.equal(groundTruthColor(), '#112233');
  assert.equal(modeColor('follow'), '#020202');
  assert.equal(operationColor('correctional'), '#060606');
  assert.equal(modeColor('nonexistent'), '#070707');
  assert.equal(operationColor('nonexistent'), '#070707');
});

test('a malformed palette is refused whole and the current one stays', () => {
  setPalette(SERVER);
  for (const bad of [null, { ...SERVER, ground_truth: 'red' }, { ...SERVER, models: [] },
    { ...SERVER, behavioral: { direct: '#12' } }, { ...SERVER, operation: [1] }]) {
    assert.throws(() => setPalette(bad), PaletteError);
  }
  assert.equal(groundTruthColor(), '#112233');
  assert.equal(modeColor('direct'), '#010101');
});

test('a model has the colour /models gave it, whatever the order models are ticked in', () => {
  setPalette(SERVER);
  setModelColors([{ name: 'mtl_s0', color: '#abcdef' }, { name: 'multinet_s0', color: '#fedcba' }]);
  assert.equal(modelColor('mtl_s0'), '#abcdef');
  assert.equal(modelColor('multinet_s0'), '#fedcba');
});

test('before /models answers, a model takes its place among the sorted names (the server rule)', () => {
  setPalette(SERVER);
  const known = ['zeta', 'alpha', 'mid'];
  assert.equal(modelColor('alpha', known), '#aa0000');
  assert.equal(modelColor('mid', known), '#00aa00');
  assert.equal(modelColor('zeta', known), '#0000aa');
  // a fourth name wraps around the model colours
  assert.equal(modelColor('zz', [...known, 'zz']), '#aa0000');
});

test('models without a valid colour in /models fall back to the rule', () => {
  setPalette(SERVER);
  setModelColors([{ name: 'b', color: 'not a colour' }, { name: 'a' }]);
  assert.equal(modelColor('a'), '#aa0000');
  assert.equal(modelColor('b'), '#00aa00');
});

test('the CSS variables carry the palette', () => {
  setPalette(SERVER);
  const css = paletteCss();
  assert.equal(css['--ground-truth'], '#112233');
  assert.equal(css['--furtive'], '#030303');
  assert.equal(css['--op-autonomous'], '#050505');
});

test('the excluded hatch colour: the server\'s, the page\'s own from an older server, never a bad one', () => {
  const own = excludedColor();
  setPalette(SERVER); // a server from before exclusions sends none
  assert.equal(excludedColor(), own);
  setPalette({ ...SERVER, excluded: '#0a0b0c' });
  assert.equal(excludedColor(), '#0a0b0c');
  assert.equal(paletteCss()['--excluded'], '#0a0b0c');
  assert.throws(() => setPalette({ ...SERVER, excluded: 'black' }), PaletteError);
  assert.equal(excludedColor(), '#0a0b0c');
});

test('run-length segments', () => {
  assert.deepEqual(toSegments([0, 0, 1, 1, 1, 0]), [
    { start: 0, stop: 2, value: 0 }, { start: 2, stop: 5, value: 1 }, { start: 5, stop: 6, value: 0 },
  ]);
  assert.deepEqual(toSegments([]), []);
});
