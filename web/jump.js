// What the jump box means: "123" is frame 123, "4.5s" or "0:04.5" a time into the run. Pure (Node's
// tests run it): the answer is a frame, or a reason a person reads; never a silent clamp.

export class JumpError extends Error {
  constructor(message) {
    super(message);
    this.name = 'JumpError';
  }
}

const TIME = /^(?:(\d+):)?(\d+(?:\.\d*)?|\.\d+)\s*s?$/;

/** The frame `text` names in a run of `frames` frames at `rate` Hz; throws JumpError if none. */
export function parseJump(text, frames, rate) {
  const t = String(text || '').trim().toLowerCase();
  if (!t) throw new JumpError('type a frame (e.g. 120) or a time (e.g. 4.5s or 1:02)');
  let frame;
  if (/^\d+$/.test(t)) {
    frame = Number(t);
  } else {
    const m = TIME.exec(t);
    if (!m || !(t.endsWith('s') || m[1] !== undefined)) {
      throw new JumpError(`“${text}” is neither a frame (120) nor a time (4.5s, 1:02)`);
    }
    const seconds = Number(m[1] || 0) * 60 + Number(m[2]);
    frame = Math.round(seconds * rate);
  }
  if (!(frame >= 0 && frame < frames)) {
    const last = ((frames - 1) / rate).toFixed(1);
    throw new JumpError(`“${text}” is outside this run: frames 0–${frames - 1}, 0–${last} s`);
  }
  return frame;
}

export const SPEEDS = [0.25, 0.5, 1, 2, 4];
