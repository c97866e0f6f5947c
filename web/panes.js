// The page's panes, resizable and remembered in this browser (localStorage): drag the edge
// between the runs and the moment, or between the moment and the tools, to widen a column; drag
// the bar above the plots to give them height; a double-click on a handle puts it back. The
// Rerun and viser views sit below the page or in a column beside the images (the choice in their
// heading), where they follow the playhead while the images and plots stay in view.

const STORE = 'multinet-view:panes';
const LIMITS = { runs: [160, 480], panels: [260, 640], views: [280, 960], plot: [50, 300] };
const DEFAULTS = { runs: 220, panels: 340, views: 440, plot: 76, beside: false };

let layout;
let panes = { ...DEFAULTS };

const clamp = (key, v) => Math.max(LIMITS[key][0], Math.min(LIMITS[key][1], Math.round(v)));

function read() {
  try {
    const v = JSON.parse(localStorage.getItem(STORE) || 'null');
    if (!v || typeof v !== 'object') return;
    for (const key of Object.keys(LIMITS)) if (Number.isFinite(v[key])) panes[key] = clamp(key, v[key]);
    panes.beside = v.beside === true;
  } catch { /* storage off or not ours: the defaults */ }
}

function save() {
  try { localStorage.setItem(STORE, JSON.stringify(panes)); } catch { /* storage off */ }
}

function apply() {
  for (const key of Object.keys(LIMITS)) { // only what was changed: the stylesheet has the rest
    const name = `--${key === 'plot' ? 'plot-h' : `${key}-w`}`;
    if (panes[key] === DEFAULTS[key]) layout.style.removeProperty(name);
    else layout.style.setProperty(name, `${panes[key]}px`);
  }
  layout.classList.toggle('views-beside', panes.beside);
  layout.dataset.panes = JSON.stringify(panes);
  const box = layout.querySelector('.views-box');
  if (panes.beside && box && !box.open) box.open = true; // beside the images: shown, so loaded
  const where = layout.querySelector('select[data-views-place]');
  if (where) where.value = panes.beside ? 'beside' : 'below';
}

/** A handle that changes `key` by the pointer's travel (`sign` -1: dragging left widens). */
function handle(key, area, className, axis, sign) {
  const h = document.createElement('div');
  h.className = `pane-handle ${className}`;
  h.dataset.paneHandle = key;
  h.style.gridArea = area;
  h.title = 'drag to resize; double-click: back to the default';
  h.addEventListener('pointerdown', (e) => {
    if (e.button !== 0) return;
    e.preventDefault();
    const start = axis === 'x' ? e.clientX : e.clientY;
    const from = panes[key];
    try { h.setPointerCapture(e.pointerId); } catch { /* a synthetic pointer */ }
    h.dataset.dragging = 'true';
    const move = (ev) => {
      panes[key] = clamp(key, from + sign * ((axis === 'x' ? ev.clientX : ev.clientY) - start));
      apply();
    };
    const up = () => {
      h.removeEventListener('pointermove', move);
      h.removeEventListener('pointerup', up);
      h.removeEventListener('pointercancel', up);
      delete h.dataset.dragging;
      save();
      window.dispatchEvent(new Event('resize')); // canvases fit their new size
    };
    h.addEventListener('pointermove', move);
    h.addEventListener('pointerup', up);
    h.addEventListener('pointercancel', up);
  });
  h.addEventListener('dblclick', () => { panes[key] = DEFAULTS[key]; apply(); save(); });
  return h;
}

/** Below the page or beside the images: a choice in the views' heading. */
function placeChoice() {
  const summary = layout.querySelector('.views-box summary');
  if (!summary) return;
  const select = document.createElement('select');
  select.dataset.viewsPlace = '';
  select.setAttribute('aria-label', 'where the Rerun and viser views sit');
  select.append(new Option('below the page', 'below'), new Option('beside the images', 'beside'));
  select.addEventListener('click', (e) => e.stopPropagation()); // not a toggle of <details>
  select.addEventListener('change', () => { panes.beside = select.value === 'beside'; apply(); save(); });
  summary.append(' ', select);
}

export function initPanes(root) {
  layout = root;
  read();
  layout.append(
    handle('runs', 'runs', 'pane-handle-end', 'x', 1),
    handle('panels', 'panels', 'pane-handle-start', 'x', -1),
    handle('views', 'views', 'pane-handle-start pane-handle-views', 'x', -1),
  );
  const plots = layout.querySelector('#plots');
  if (plots) plots.before(handle('plot', '', 'pane-handle-row', 'y', -1));
  placeChoice();
  apply();
}
