// The jump box (web/jump.js): frames and times name a frame of the run; anything else, or a place
// outside the run, is a reason, never a silent clamp.

import assert from 'node:assert/strict';
import { test } from 'node:test';

import { JumpError, parseJump } from '../../web/jump.js';

test('a whole number is a frame, a time in seconds or m:ss is a frame at the rate', () => {
  assert.equal(parseJump('120', 360, 30), 120);
  assert.equal(parseJump(' 4.5s ', 360, 30), 135);
  assert.equal(parseJump('0:04.5', 360, 30), 135);
  assert.equal(parseJump('1:00', 3600, 30), 1800);
  assert.equal(parseJump('0s', 10, 30), 0);
});

test('a place outside the run says the run\'s range', () => {
  assert.throws(() => parseJump('360', 360, 30), (e) => e instanceof JumpError && /frames 0–359, 0–12.0 s/.test(e.message));
  assert.throws(() => parseJump('13s', 360, 30), JumpError);
});

test('nonsense is said, not read as frame 0', () => {
  for (const bad of ['', 'abc', '-3', '4.5', '1:2:3', 's']) {
    assert.throws(() => parseJump(bad, 360, 30), JumpError, bad);
  }
});
