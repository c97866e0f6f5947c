// One drawing loop for the page: views register a draw function, anything that changes what is
// shown calls invalidate(), and everything is drawn once in the next animation frame. The loop
// counts the frames it draws, so the page can say (data-fps) how smoothly it scrubs.

const painters = new Set();
let pending = false;
const drawn = []; // timestamps (ms) of recent draws

export function addPainter(fn) {
  painters.add(fn);
  invalidate();
}

export function invalidate() {
  if (pending) return;
  pending = true;
  requestAnimationFrame(paint);
}

let paintMs = 0; // a running average of how long one paint takes

function paint(now) {
  pending = false;
  const t0 = performance.now();
  for (const fn of painters) fn(now);
  paintMs = 0.9 * paintMs + 0.1 * (performance.now() - t0);
  document.body.dataset.paintMs = paintMs.toFixed(2);
  drawn.push(now);
  while (drawn.length && now - drawn[0] > 1000) drawn.shift();
  document.body.dataset.fps = String(drawn.length);
  drawCount += 1;
}

let drawCount = 0;

/** How many frames the loop has drawn since the page opened (for measuring a drag). */
export const framesDrawn = () => drawCount;
