// Checking a form field (web/form-check.js): every bad value is a message naming the field and its
// limits; an empty optional field is fine (its default applies, as the placeholder says).

import assert from 'node:assert/strict';
import { test } from 'node:test';

import { fieldProblem } from '../../web/form-check.js';

const batch = { label: 'Batch size', type: 'number', min: 1, max: 4096, integer: true, required: false };

test('a negative batch size is said with the limits, not replaced by the default', () => {
  assert.equal(fieldProblem(batch, '-3'), 'Batch size must be a whole number from 1 to 4096, not -3');
  assert.match(fieldProblem(batch, '2.5'), /whole number/);
  assert.match(fieldProblem({ ...batch, badInput: true }, ''), /not a number/);
});

test('an empty optional field is fine; an empty required one is not', () => {
  assert.equal(fieldProblem(batch, ''), null);
  assert.equal(fieldProblem(batch, ' 64 '), null);
  assert.equal(fieldProblem({ label: 'Epochs', type: 'number', min: 1, required: true, integer: true }, ''), 'Epochs is needed');
});

test('real numbers, lower bounds only, and patterns', () => {
  const lr = { label: 'Learning rate', type: 'number', min: 0.001, max: 10, integer: false };
  assert.equal(fieldProblem(lr, '0.5'), null);
  assert.equal(fieldProblem(lr, '0'), 'Learning rate must be a number from 0.001 to 10, not 0');
  assert.equal(fieldProblem({ label: 'Trials', type: 'number', min: 2, integer: true }, '1'),
    'Trials must be a whole number of at least 2, not 1');
  const name = { label: 'Name', type: 'text', pattern: '[A-Za-z0-9][A-Za-z0-9_.-]*', patternHint: 'letters, digits, _ . -' };
  assert.equal(fieldProblem(name, 'ok_1'), null);
  assert.equal(fieldProblem(name, '../x'), 'Name: “../x” — letters, digits, _ . -');
});

test('moments per epoch below the batch size is said with the batch size it must reach', () => {
  const mpe = { label: 'Moments per epoch', type: 'number', min: 1, integer: true,
    atLeast: { value: 64, what: 'the batch size', why: 'an epoch needs at least one whole batch' } };
  assert.equal(fieldProblem(mpe, '32'),
    'Moments per epoch must be at least the batch size (64), not 32: an epoch needs at least one whole batch');
  assert.equal(fieldProblem(mpe, '64'), null);
  assert.equal(fieldProblem(mpe, ''), null);
});
