// Rerun's Viewer Control API, as the web viewer's WebHandle takes it: protobuf bytes of
// `rerun.viewer_control.v1alpha1.ViewerControlRequest` in, and `GetStateResponse` bytes out of
// `viewer_state()`. In rerun 0.41 to 0.47 this is the WebHandle's only way to the time cursor
// (its older set_time_for_timeline, which @rerun-io/web-viewer 0.33's set_current_time wraps,
// is gone). The field numbers below are held to the installed wheel's own descriptor by
// tests/unit/viewer/test_rerun_control_fields.py, which reads it out of the `rerun` binary; the
// few messages needed are written and read here by hand, which is less than a protobuf library
// would add to the page. Pure functions: `node --test` can run them.

const LEN = 2;
const VARINT = 0;
const utf8 = new TextEncoder();
const text = new TextDecoder();

// ViewerControlRequest.kind fields
const CLOSE = 1;
const OPEN = 4;
const SET_TIME_CURSOR = 6;
// PlayState
export const PAUSED = 1;
export const PLAYING = 2;
export const FOLLOWING = 3;

function varint(value) {
  let v = BigInt.asUintN(64, BigInt(value));
  const out = [];
  do {
    let byte = Number(v & 0x7fn);
    v >>= 7n;
    if (v) byte |= 0x80;
    out.push(byte);
  } while (v);
  return out;
}

function concat(parts) {
  const out = new Uint8Array(parts.reduce((n, p) => n + p.length, 0));
  let at = 0;
  for (const p of parts) { out.set(p, at); at += p.length; }
  return out;
}

function key(field, wire) { return Uint8Array.from(varint((field << 3) | wire)); }
function len(field, bytes) { return concat([key(field, LEN), Uint8Array.from(varint(bytes.length)), bytes]); }
function num(field, value) { return concat([key(field, VARINT), Uint8Array.from(varint(value))]); }
function str(field, s) { return len(field, utf8.encode(s)); }

/** Move the time cursor of the active recording on `timeline` to `time`, with a play state. */
export function setTimeCursor(timeline, time, playState = PAUSED) {
  const request = concat([
    len(2, str(1, timeline)), // Timeline { name }
    len(3, num(1, Math.round(time))), // TimelineTime { time }
    num(5, playState),
  ]);
  return len(SET_TIME_CURSOR, request);
}

/** Keep showing the newest time of the active recording (SetTimeCursorRequest { play_state }). */
export function follow() { return len(SET_TIME_CURSOR, num(5, FOLLOWING)); }

/** Close every open recording (CloseRequest { all: true }). */
export function closeAll() { return len(CLOSE, num(2, 1)); }

/** Open a URL (OpenRequest { url }). */
export function openUrl(url) { return len(OPEN, str(1, url)); }

/** The fields of one message: field number -> list of values (Uint8Array or BigInt). */
export function readFields(bytes) {
  const fields = new Map();
  let at = 0;
  const readVarint = () => {
    let result = 0n;
    let shift = 0n;
    for (;;) {
      if (at >= bytes.length) throw new RangeError('truncated varint');
      const b = bytes[at++];
      result |= BigInt(b & 0x7f) << shift;
      if (!(b & 0x80)) return result;
      shift += 7n;
    }
  };
  while (at < bytes.length) {
    const k = Number(readVarint());
    const field = k >> 3;
    const wire = k & 7;
    let value;
    if (wire === VARINT) value = readVarint();
    else if (wire === LEN) {
      const n = Number(readVarint());
      value = bytes.subarray(at, at + n);
      at += n;
    } else if (wire === 1) { value = bytes.subarray(at, at + 8); at += 8; }
    else if (wire === 5) { value = bytes.subarray(at, at + 4); at += 4; }
    else throw new RangeError(`unsupported wire type ${wire}`);
    if (!fields.has(field)) fields.set(field, []);
    fields.get(field).push(value);
  }
  return fields;
}

const first = (fields, n) => (fields.get(n) || [])[0];

/**
 * From `viewer_state()` bytes (GetStateResponse): the active recording's store id, its
 * current timeline, time and play state, or null when no recording is open.
 */
export function activeTime(stateBytes) {
  const state = readFields(stateBytes);
  const active = first(state, 2) && text.decode(first(state, 2));
  for (const rec of state.get(3) || []) { // ViewerRecording
    const r = readFields(rec);
    const storeId = text.decode(first(r, 1) || new Uint8Array());
    if (active && storeId !== active) continue;
    const cursor = first(r, 3) && readFields(first(r, 3)); // TimeCursor
    if (!cursor) return { storeId, timeline: null, time: null, playState: Number(first(r, 5) || 0) };
    const timeline = first(cursor, 1) && text.decode(first(readFields(first(cursor, 1)), 1) || new Uint8Array());
    const tt = first(cursor, 3); // TimelineTime; proto3 leaves a 0 time out
    const t = tt === undefined ? undefined : (first(readFields(tt), 1) ?? 0n);
    return {
      storeId,
      timeline: timeline || null,
      time: t === undefined ? null : Number(BigInt.asIntN(64, t)),
      playState: Number(first(r, 5) || 0),
    };
  }
  return null;
}
