// Which frame playback shows at a tick (pure; Node's tests run it). The clock says where the
// playhead should be; the page prefers a frame whose images are decoded to the exact clock.

const MAX_LAG_S = 0.25; // how far (in the viewer's seconds) the shown frame may trail the clock

/**
 * Where the playhead goes at this tick: the clock's frame when its images are loaded; else the
 * furthest loaded moment between the shown frame and the clock's (exact images, a few frames
 * skipped); else it holds while it trails by at most MAX_LAG_S or two strides (the cache
 * then asks for every stride-th moment only), and only then keeps time with a nearby image
 * (the moment view keeps its last image: never a blank one).
 * `rate`: frames per second of the viewer's clock (frame rate x speed); `loaded(f)`: whether
 * moment f's images are decoded; `stride`: playStride's answer.
 */
export function playFrame(shown, clock, rate, loaded, stride = 1) {
  if (clock <= shown || loaded(clock)) return clock;
  for (let f = clock - 1; f > shown; f -= 1) if (loaded(f)) return f;
  const limit = Math.max(1, Math.round(MAX_LAG_S * rate), 2 * stride);
  return clock - shown <= limit ? shown : clock;
}

/**
 * Which moments playback can show exactly: every one when the cache can fetch two images a
 * frame (a moment shares its t-1 images with the one before), else every `stride`-th (four
 * images each), so the images arrive in time and the shown frames stay exact; at most
 * rate/10, so playback still shows ten moments a second.
 * `rate`: frames a second; `throughput`: images a second the cache fetches and decodes.
 */
export function playStride(rate, throughput) {
  const budget = 0.8 * Math.max(1, throughput);
  if (2 * rate <= budget) return 1;
  // at least ten moments a second are shown: a server slower than that gets nearby images
  return Math.min(Math.max(2, Math.round(rate / 10)), Math.max(2, Math.ceil((4 * rate) / budget)));
}
