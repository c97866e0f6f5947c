// Rerun's Viewer Control messages as web/rerun/control.js writes and reads them: the field
// numbers of the rerun wheel's own descriptor (0.41 to 0.47; held to the installed wheel by
// tests/unit/viewer/test_rerun_control_fields.py) (ViewerControlRequest.set_time_cursor = 6, close = 1,
// SetTimeCursorRequest.timeline = 2, time = 3, play_state = 5; GetStateResponse.active_store_id
// = 2, recordings = 3; ViewerRecording.store_id = 1, current_time = 3, play_state = 5).

import assert from 'node:assert/strict';
import { test } from 'node:test';

import {
  activeTime, closeAll, follow, FOLLOWING, PAUSED, readFields, setTimeCursor,
} from '../../web/rerun/control.js';

const utf8 = new TextEncoder();
const text = new TextDecoder();

function msg(...fields) { // [number, Uint8Array | number] pairs -> protobuf bytes
  const out = [];
  for (const [n, v] of fields) {
    if (typeof v === 'number') out.push((n << 3) | 0, v);
    else out.push((n << 3) | 2, v.length, ...v);
  }
  return Uint8Array.from(out);
}

test('setTimeCursor writes the timeline, the time and a paused play state', () => {
  const outer = readFields(setTimeCursor('frame', 42));
  assert.deepEqual([...outer.keys()], [6]);
  const req = readFields(outer.get(6)[0]);
  assert.equal(text.decode(readFields(req.get(2)[0]).get(1)[0]), 'frame');
  assert.equal(readFields(req.get(3)[0]).get(1)[0], 42n);
  assert.equal(req.get(5)[0], BigInt(PAUSED));
});

test('a large frame is a multi-byte varint, and close all is CloseRequest { all: true }', () => {
  const req = readFields(readFields(setTimeCursor('frame', 300_000)).get(6)[0]);
  assert.equal(readFields(req.get(3)[0]).get(1)[0], 300000n);
  assert.deepEqual([...closeAll()], [0x0a, 2, 0x10, 1]);
});

test('activeTime reads the active recording, and a time of 0 that proto3 leaves out', () => {
  const cursor = (name, time) => msg([1, msg([1, utf8.encode(name)])],
    [3, time === 0 ? new Uint8Array() : msg([1, time])]);
  const rec = (id, name, time) => msg([1, utf8.encode(id)], [3, cursor(name, time)], [5, 1]);
  const state = msg([2, utf8.encode('Recording:b')], [3, rec('Recording:a', 'frame', 7)],
    [3, rec('Recording:b', 'frame', 0)]);
  assert.deepEqual(activeTime(state),
    { storeId: 'Recording:b', timeline: 'frame', time: 0, playState: 1 });
  assert.equal(activeTime(new Uint8Array()), null);
});

test('follow is a SetTimeCursorRequest holding only the following play state', () => {
  const outer = readFields(follow());
  assert.deepEqual([...outer.keys()], [6]);
  const req = readFields(outer.get(6)[0]);
  assert.deepEqual([...req.keys()], [5]);
  assert.equal(req.get(5)[0], BigInt(FOLLOWING));
});
