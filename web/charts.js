// Small SVG charts for loss curves and result plots: lines with optional 95% CI bands, axes with
// a few ticks, a legend. No library; everything here works offline.

const SVG = 'http://www.w3.org/2000/svg';

function el(name, attrs = {}, text = '') {
  const node = document.createElementNS(SVG, name);
  for (const [k, v] of Object.entries(attrs)) node.setAttribute(k, String(v));
  if (text) node.textContent = text;
  return node;
}

function niceTicks(lo, hi, count = 4) {
  if (!(hi > lo)) return [lo];
  const raw = (hi - lo) / count;
  const mag = 10 ** Math.floor(Math.log10(raw));
  const step = [1, 2, 5, 10].map((m) => m * mag).find((s) => s >= raw) || raw;
  const out = [];
  for (let v = Math.ceil(lo / step) * step; v <= hi + step * 1e-9; v += step) out.push(v);
  return out;
}

const fmtTick = (v) => (Math.abs(v) >= 100 || Number.isInteger(v) ? String(Math.round(v)) : Number(v.toPrecision(3)).toString());

/**
 * series: [{name, color, points: [[x, y|null], ...], band?: [[x, low, high], ...]}]
 * Returns an <svg> element (data-chart, data-series=count) sized width x height.
 */
export function lineChart(series, { width = 320, height = 160, xLabel = '', yLabel = '', title = '' } = {}) {
  const pad = { left: 46, right: 8, top: title ? 20 : 8, bottom: 30 };
  const svg = el('svg', { width, height, viewBox: `0 0 ${width} ${height}`, class: 'chart', role: 'img' });
  svg.dataset.chart = 'line';
  svg.dataset.series = String(series.length);
  const pts = series.flatMap((s) => [
    ...s.points.filter((p) => p[1] !== null && Number.isFinite(p[1])),
    ...(s.band || []).flatMap((b) => [[b[0], b[1]], [b[0], b[2]]]).filter((p) => p[1] !== null && Number.isFinite(p[1])),
  ]);
  if (title) svg.append(el('text', { x: pad.left, y: 13, class: 'chart-title' }, title));
  if (!pts.length) {
    svg.append(el('text', { x: width / 2, y: height / 2, 'text-anchor': 'middle', class: 'chart-empty' }, 'no values yet'));
    return svg;
  }
  let [x0, x1] = [Math.min(...pts.map((p) => p[0])), Math.max(...pts.map((p) => p[0]))];
  let [y0, y1] = [Math.min(0, ...pts.map((p) => p[1])), Math.max(...pts.map((p) => p[1]))];
  if (x1 === x0) { x0 -= 1; x1 += 1; }
  if (y1 === y0) y1 = y0 + 1;
  y1 *= 1.05;
  const X = (x) => pad.left + ((x - x0) / (x1 - x0)) * (width - pad.left - pad.right);
  const Y = (y) => height - pad.bottom - ((y - y0) / (y1 - y0)) * (height - pad.top - pad.bottom);
  for (const t of niceTicks(y0, y1)) {
    svg.append(el('line', { x1: pad.left, x2: width - pad.right, y1: Y(t), y2: Y(t), class: 'chart-grid' }));
    svg.append(el('text', { x: pad.left - 4, y: Y(t) + 3, 'text-anchor': 'end', class: 'chart-tick' }, fmtTick(t)));
  }
  for (const t of niceTicks(x0, x1, 5)) {
    svg.append(el('text', { x: X(t), y: height - pad.bottom + 12, 'text-anchor': 'middle', class: 'chart-tick' }, fmtTick(t)));
  }
  if (xLabel) svg.append(el('text', { x: (pad.left + width - pad.right) / 2, y: height - 4, 'text-anchor': 'middle', class: 'chart-label' }, xLabel));
  if (yLabel) svg.append(el('text', { x: 10, y: pad.top + 4, class: 'chart-label' }, yLabel));
  series.forEach((s, k) => {
    const band = (s.band || []).filter((b) => Number.isFinite(b[1]) && Number.isFinite(b[2]));
    if (band.length > 1) {
      const d = [...band.map((b) => `${X(b[0])},${Y(b[2])}`), ...band.slice().reverse().map((b) => `${X(b[0])},${Y(b[1])}`)];
      svg.append(el('polygon', { points: d.join(' '), fill: s.color, opacity: 0.18 }));
    }
    const good = s.points.filter((p) => p[1] !== null && Number.isFinite(p[1]));
    if (good.length > 1) svg.append(el('polyline', { points: good.map((p) => `${X(p[0])},${Y(p[1])}`).join(' '), fill: 'none', stroke: s.color, 'stroke-width': 2 }));
    for (const p of good) svg.append(el('circle', { cx: X(p[0]), cy: Y(p[1]), r: 2.5, fill: s.color }));
    const lx = pad.left + 6 + k * 120;
    svg.append(el('rect', { x: lx, y: pad.top + 2, width: 10, height: 3, fill: s.color }));
    svg.append(el('text', { x: lx + 14, y: pad.top + 7, class: 'chart-legend' }, s.name));
  });
  return svg;
}
