// Excluded frames on the timeline: a hatched band over the mode rows wherever a person left
// frames out of the data (Labels tab, key X). The ranges are the server's (`exclusions` of
// GET /runs/{run}/labels); the page draws them and decides nothing about which moments they
// remove (the core does: a moment is out if any of its frames is excluded).

import { excludedColor } from './modes.js';
import { state } from './state.js';

const STRIPE = 6; // pixels between hatch lines

/** The excluded ranges of the shown run, [{start, stop, reason}], in frame order. */
export function exclusions() {
  return (state.labels && state.labels.exclusions) || [];
}

/** The exclusion that holds `frame`, or null. */
export function exclusionAt(frame) {
  return exclusions().find((e) => e.start <= frame && frame < e.stop) || null;
}

/**
 * Hatch the excluded ranges into the timeline's static layer `g`, over rows [y, y + h).
 * `xOf(frame)` is the timeline's frame -> x. Returns what was drawn as "start-stop" strings,
 * which the timeline puts on its canvas (`data-exclusions`) for tests and screen readers.
 */
export function drawExclusions(g, xOf, [y, h]) {
  const drawn = [];
  const colour = excludedColor();
  for (const e of exclusions()) {
    const x0 = xOf(e.start);
    const w = Math.max(xOf(e.stop) - x0, 2);
    g.save();
    g.beginPath();
    g.rect(x0, y, w, h);
    g.clip();
    g.fillStyle = 'rgba(255, 255, 255, 0.45)'; // wash the modes out under the hatch
    g.fillRect(x0, y, w, h);
    g.strokeStyle = colour;
    g.lineWidth = 1.5;
    g.beginPath();
    for (let x = x0 - h; x < x0 + w; x += STRIPE) {
      g.moveTo(x, y + h);
      g.lineTo(x + h, y);
    }
    g.stroke();
    g.fillStyle = colour;
    g.fillRect(x0, y, w, 2); // a solid edge on top, so a one-frame exclusion still shows
    g.restore();
    drawn.push(`${e.start}-${e.stop}`);
  }
  return drawn;
}
