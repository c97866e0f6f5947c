// Small SVG charts for loss curves and result plots: lines with optional 95% CI bands, axes with
// a few ticks, a legend. No library; everything here works offline. The legend sits in its own
// row above the plot (never over a line), the y label is turned along the axis left of the tick
// labels (never over one), and x values that are all whole numbers (epochs) get whole ticks.

const SVG = 'http://www.w3.org/2000/svg';
const TICK_CHAR_PX = 5.4; // a 9 px tick digit, about
const LEGEND_CHAR_PX = 5.8; // a 10 px legend letter, about

function el(name, attrs = {}, text = '') {
  const node = document.createElementNS(SVG, name);
  for (const [k, v] of Object.entries(attrs)) node.setAttribute(k, String(v));
  if (text) node.textContent = text;
  return node;
}

/** About `count` round ticks from lo to hi; with `integer`, whole numbers only (step >= 1). */
export function niceTicks(lo, hi, count = 4, integer = false) {
  if (!(hi > lo)) return [lo];
  const raw = (hi - lo) / count;
  const mag = 10 ** Math.floor(Math.log10(raw));
  let step = [1, 2, 5, 10].map((m) => m * mag).find((s) => s >= raw) || raw;
  if (integer) step = Math.max(1, Math.round(step));
  const out = [];
  for (let v = Math.ceil(lo / step) * step; v <= hi + step * 1e-9; v += step) out.push(Number(v.toPrecision(12)));
  return out;
}

const fmtTick = (v) => (Math.abs(v) >= 100 || Number.isInteger(v) ? String(Math.round(v)) : Number(v.toPrecision(3)).toString());

/** Where each legend entry goes: rows of [x, y] that wrap at the chart's width. */
function legendPlaces(names, left, right, top) {
  const places = [];
  let x = left;
  let y = top;
  for (const name of names) {
    const w = 16 + name.length * LEGEND_CHAR_PX + 12;
    if (x > left && x + w > right) { x = left; y += 13; }
    places.push([x, y]);
    x += w;
  }
  return { places, bottom: y + 6 };
}

/**
 * series: [{name, color, points: [[x, y|null], ...], band?: [[x, low, high], ...]}]
 * Returns an <svg> element (data-chart, data-series=count, data-x-ticks) sized width x height.
 */
export function lineChart(series, { width = 320, height = 160, xLabel = '', yLabel = '', title = '' } = {}) {
  const svg = el('svg', { width, height, viewBox: `0 0 ${width} ${height}`, class: 'chart', role: 'img' });
  svg.dataset.chart = 'line';
  svg.dataset.series = String(series.length);
  const pts = series.flatMap((s) => [
    ...s.points.filter((p) => p[1] !== null && Number.isFinite(p[1])),
    ...(s.band || []).flatMap((b) => [[b[0], b[1]], [b[0], b[2]]]).filter((p) => p[1] !== null && Number.isFinite(p[1])),
  ]);
  if (title) svg.append(el('text', { x: 8, y: 13, class: 'chart-title' }, title));
  if (!pts.length) {
    svg.append(el('text', { x: width / 2, y: height / 2, 'text-anchor': 'middle', class: 'chart-empty' }, 'no values yet'));
    return svg;
  }
  let [x0, x1] = [Math.min(...pts.map((p) => p[0])), Math.max(...pts.map((p) => p[0]))];
  let [y0, y1] = [Math.min(0, ...pts.map((p) => p[1])), Math.max(...pts.map((p) => p[1]))];
  const wholeX = pts.every((p) => Number.isInteger(p[0]));
  if (x1 === x0) { x0 -= 1; x1 += 1; }
  if (y1 === y0) y1 = y0 + 1;
  y1 *= 1.05;
  const yTicks = niceTicks(y0, y1);
  const tickChars = Math.max(...yTicks.map((t) => fmtTick(t).length));
  const left = (yLabel ? 16 : 4) + tickChars * TICK_CHAR_PX + 6;
  const right = width - 8;
  const legend = legendPlaces(series.map((s) => s.name), left, right, (title ? 20 : 4) + 6);
  const pad = { left, right: 8, top: legend.bottom + 6, bottom: xLabel ? 30 : 18 };
  const X = (x) => pad.left + ((x - x0) / (x1 - x0)) * (width - pad.left - pad.right);
  const Y = (y) => height - pad.bottom - ((y - y0) / (y1 - y0)) * (height - pad.top - pad.bottom);
  for (const t of yTicks) {
    svg.append(el('line', { x1: pad.left, x2: width - pad.right, y1: Y(t), y2: Y(t), class: 'chart-grid' }));
    svg.append(el('text', { x: pad.left - 4, y: Y(t) + 3, 'text-anchor': 'end', class: 'chart-tick', 'data-axis': 'y' }, fmtTick(t)));
  }
  const xTicks = niceTicks(x0, x1, 5, wholeX);
  for (const t of xTicks) {
    svg.append(el('text', { x: X(t), y: height - pad.bottom + 12, 'text-anchor': 'middle', class: 'chart-tick', 'data-axis': 'x' }, fmtTick(t)));
  }
  svg.dataset.xTicks = xTicks.map(fmtTick).join(',');
  if (xLabel) svg.append(el('text', { x: (pad.left + width - pad.right) / 2, y: height - 4, 'text-anchor': 'middle', class: 'chart-label' }, xLabel));
  if (yLabel) {
    const cy = (pad.top + height - pad.bottom) / 2;
    svg.append(el('text', { x: 11, y: cy, 'text-anchor': 'middle', transform: `rotate(-90 11 ${cy})`, class: 'chart-label', 'data-axis-label': 'y' }, yLabel));
  }
  const plot = el('g', { 'data-plot-area': '' });
  series.forEach((s, k) => {
    const band = (s.band || []).filter((b) => Number.isFinite(b[1]) && Number.isFinite(b[2]));
    if (band.length > 1) {
      const d = [...band.map((b) => `${X(b[0])},${Y(b[2])}`), ...band.slice().reverse().map((b) => `${X(b[0])},${Y(b[1])}`)];
      plot.append(el('polygon', { points: d.join(' '), fill: s.color, opacity: 0.18 }));
    }
    const good = s.points.filter((p) => p[1] !== null && Number.isFinite(p[1]));
    if (good.length > 1) plot.append(el('polyline', { points: good.map((p) => `${X(p[0])},${Y(p[1])}`).join(' '), fill: 'none', stroke: s.color, 'stroke-width': 2 }));
    for (const p of good) plot.append(el('circle', { cx: X(p[0]), cy: Y(p[1]), r: 2.5, fill: s.color }));
    const [lx, ly] = legend.places[k];
    const item = el('g', { 'data-legend': s.name });
    item.append(el('rect', { x: lx, y: ly - 4, width: 12, height: 3, fill: s.color }));
    item.append(el('text', { x: lx + 16, y: ly, class: 'chart-legend' }, s.name));
    svg.append(item);
  });
  svg.append(plot);
  return svg;
}
