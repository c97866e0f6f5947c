// Which frame playback shows (web/play-clock.js): the exact clock frame when loaded, else the
// furthest loaded one before it, else it holds briefly, and keeps time past the lag bound.

import assert from 'node:assert/strict';
import { test } from 'node:test';

import { playFrame, playStride } from '../../web/play-clock.js';

const loadedUpTo = (n) => (f) => f <= n;

test('the clock frame when its images are loaded', () => {
  assert.equal(playFrame(10, 14, 120, loadedUpTo(100)), 14);
});

test('else the furthest loaded frame between the shown one and the clock', () => {
  assert.equal(playFrame(10, 20, 120, loadedUpTo(16)), 16);
});

test('nothing loaded ahead: hold while trailing under a quarter second, then keep time', () => {
  assert.equal(playFrame(10, 30, 120, loadedUpTo(10)), 10); // 20 frames = 0.17 s at 4x
  assert.equal(playFrame(10, 50, 120, loadedUpTo(10)), 50); // 40 frames = 0.33 s
});

test('playback asks for every moment when the cache keeps up, else for every few', () => {
  assert.equal(playStride(30, 200), 1); // 1x: 60 images a second of 160
  assert.equal(playStride(120, 120), 5); // 4x on a slow server: 480 / 96
  assert.equal(playStride(120, 10), 12); // a crawling server: still ten moments a second
  assert.ok(playStride(120, 1000) === 1);
});

test('with a stride, playback waits up to two strides for the next moment to load', () => {
  assert.equal(playFrame(0, 23, 120, loadedUpTo(0), 12), 0);
  assert.equal(playFrame(0, 31, 120, loadedUpTo(0), 12), 31);
});
