// The HTTP API of multinet-view (docs/API.md), as small async functions.
// Every failure becomes an ApiError whose message is readable by a person: the server's
// `detail` when it gave one, otherwise what went wrong and with which request.

export const API = '/api/v1';

export class ApiError extends Error {
  constructor(message, { status = 0, path = '', detail = null, offline = false } = {}) {
    super(message);
    this.name = 'ApiError';
    this.status = status;
    this.path = path;
    this.detail = detail;
    this.offline = offline; // the server did not answer at all: the page's one offline state says so
  }
}

// ------------------------------------------------------------------ the one connection state
// A request the server does not answer marks the page offline (once, however many requests
// fail); while offline the page asks /health every second, and the first answer marks it online
// again and tells `onReconnect` listeners, which refetch what failed.

const RETRY_MS = 1000;
const connection = { online: true, since: 0, timer: null, listeners: new Set(), reconnects: new Set() };

/** Whether the server answered the latest request. */
export const isOnline = () => connection.online;

/** `fn(online)` whenever the page goes offline or comes back. */
export function onConnection(fn) { connection.listeners.add(fn); }

/** `fn()` once each time the server answers again after being offline. */
export function onReconnect(fn) { connection.reconnects.add(fn); }

function setOnline(online) {
  if (connection.online === online) return;
  connection.online = online;
  connection.since = Date.now();
  for (const fn of connection.listeners) fn(online);
  if (online) {
    clearTimeout(connection.timer);
    connection.timer = null;
    for (const fn of connection.reconnects) fn();
  } else {
    probe();
  }
}

function probe() {
  connection.timer = setTimeout(async () => {
    try {
      const r = await fetch(`${API}/health`, { cache: 'no-store' });
      if (r.ok) { setOnline(true); return; }
    } catch { /* still offline */ }
    if (!connection.online) probe();
  }, RETRY_MS);
}

/** A request failed without an answer (fetch's TypeError): the page is offline. */
export function markOffline() { setOnline(false); }

/** Some request was answered: the page is online. */
export function markOnline() { setOnline(true); }

/** The error for a request the server did not answer. */
export function offlineError(what, path = '') {
  markOffline();
  return new ApiError(`the server did not answer ${what} (is multinet-view serve running?)`, { path, offline: true });
}

/** The reason in a FastAPI error body: a string, or the first of a 422 list. */
function reasonOf(body) {
  if (!body || body.detail === undefined) return null;
  const d = body.detail;
  if (typeof d === 'string') return d;
  if (Array.isArray(d) && d.length) {
    return d.map((e) => `${(e.loc || []).slice(1).join('.') || 'request'}: ${e.msg}`).join('; ');
  }
  return JSON.stringify(d);
}

async function send(path, { method = 'GET', body, signal, accept202 = false } = {}) {
  const init = { method, signal, headers: {} };
  if (body !== undefined) {
    init.headers['Content-Type'] = 'application/json';
    init.body = JSON.stringify(body);
  }
  let response;
  try {
    response = await fetch(API + path, init);
  } catch (e) {
    if (e.name === 'AbortError') throw e;
    throw offlineError(`${method} ${path}`, path);
  }
  markOnline();
  let data = null;
  const type = response.headers.get('Content-Type') || '';
  if (type.includes('application/json')) {
    try { data = await response.json(); } catch { data = null; }
  }
  if (!response.ok) {
    const reason = reasonOf(data) || `${response.status} ${response.statusText}`;
    throw new ApiError(reason, { status: response.status, path, detail: data && data.detail });
  }
  if (response.status === 202 && !accept202) {
    throw new ApiError(`${path} is still being computed`, { status: 202, path });
  }
  return { status: response.status, data };
}

export const getJson = async (path, opts) => (await send(path, opts)).data;
export const postJson = async (path, body, opts) =>
  (await send(path, { ...opts, method: 'POST', body })).data;

const enc = encodeURIComponent;

export const getHealth = () => getJson('/health');
export const listRuns = () => getJson('/runs');
/** The runs list filtered, searched and sorted by the server: `query` is GET /runs' params. */
export const findRuns = (query) => {
  const q = new URLSearchParams(Object.entries(query).filter(([, v]) => v !== '' && v != null));
  return getJson(`/runs${q.toString() ? `?${q}` : ''}`);
};
export const thumbnailUrl = (run) => `${API}/runs/${enc(run)}/thumbnail`;
export const getHealthReport = () => getJson('/health-report');
export const getRun = (run) => getJson(`/runs/${enc(run)}`);
export const getSignals = (run) => getJson(`/runs/${enc(run)}/signals`);
export const frameUrl = (run, index, camera) =>
  `${API}/runs/${enc(run)}/frames/${index}?camera=${camera}`;

export const getLabels = (run) => getJson(`/runs/${enc(run)}/labels`);
export const editLabels = (run, edit) => postJson(`/runs/${enc(run)}/labels/edits`, edit);
export const undoLabels = (run, version) => postJson(`/runs/${enc(run)}/labels/undo`, { version });
export const excludeFrames = (run, edit) => postJson(`/runs/${enc(run)}/labels/exclusions`, edit);
export const reviewFrames = (run, edit) => postJson(`/runs/${enc(run)}/labels/reviews`, edit);

export const listModels = () => getJson('/models');

/**
 * A model's predictions for a whole run. The server answers 202 while it computes them;
 * poll until ready, telling `onProgress(fraction, body)` how far it is. `window()`, when given,
 * names the frames to predict first ({start, stop}, asked afresh at every poll, so a seek
 * reorders the work); each 202 then carries those frames' values done so far (`body.window`).
 */
export function getPredictions(run, model, { onProgress, signal, everyMs = 400, window } = {}) {
  const base = `/runs/${enc(run)}/predictions?model=${enc(model)}`;
  const path = () => {
    const w = window && window();
    return w ? `${base}&start=${w.start}&stop=${w.stop}` : base;
  };
  return poll(path, { signal, everyMs, onProgress: onProgress && ((d) => onProgress(Number(d && d.progress) || 0, d)) });
}

/** GET `path` (a string, or a function asked at every poll) until it answers 200, handing each
 * 202 body to `onProgress`; a 4xx/5xx throws once. */
async function poll(path, { onProgress, signal, everyMs = 400 } = {}) {
  for (;;) {
    const { status, data } = await send(typeof path === 'function' ? path() : path, { signal, accept202: true });
    if (status === 200) return data;
    if (onProgress) onProgress(data);
    await new Promise((resolve, reject) => {
      const t = setTimeout(resolve, everyMs);
      if (signal) signal.addEventListener('abort', () => { clearTimeout(t); reject(new DOMException('aborted', 'AbortError')); }, { once: true });
    });
  }
}

/**
 * The server's scores of some models on a run's split (`val`, `train` or `all`): per-mode losses,
 * worst moments, ΔLoss %, disagreement. 202 while predictions compute: `onProgress({model: p})`.
 */
export function getScores(run, models, split, { onProgress, signal, everyMs = 400 } = {}) {
  const path = `/runs/${enc(run)}/scores?models=${enc(models.join(','))}&split=${enc(split)}`;
  return poll(path, { signal, everyMs, onProgress: onProgress && ((d) => onProgress((d && d.progress) || {})) });
}

export const getPalette = () => getJson('/palette');

export const getTrajectories = (run, frame, models, minPx = 0, signal) =>
  getJson(`/runs/${enc(run)}/trajectories/${frame}?models=${enc(models.join(','))}&min_px=${minPx}`, { signal });

/** A model's paths under every behavioral mode at one frame (web/counterfactual.js). */
export const getCounterfactual = (run, frame, model, minPx = 0, signal) =>
  getJson(`/runs/${enc(run)}/counterfactuals/${frame}?model=${enc(model)}&min_px=${minPx}`, { signal });

/** A run's mode-sensitivity lane for a model: 202 with progress while it computes, then 200. */
export function getSensitivity(run, model, { onProgress, signal, everyMs = 400 } = {}) {
  const path = `/runs/${enc(run)}/sensitivity?model=${enc(model)}`;
  return poll(path, { signal, everyMs, onProgress: onProgress && ((d) => onProgress(Number(d && d.progress) || 0)) });
}

export const listJobs = () => getJson('/jobs');
export const getJobRules = () => getJson('/jobs/rules');
export const getJob = (id) => getJson(`/jobs/${enc(id)}`);
export const startJob = (kind, params) => postJson('/jobs', { kind, params });
export const cancelJob = (id) => postJson(`/jobs/${enc(id)}/cancel`, {});
/** fetch, with a request the server does not answer marking the page offline. */
async function fetchText(path) {
  try {
    const r = await fetch(API + path);
    markOnline();
    return r;
  } catch (e) {
    if (e.name === 'AbortError') throw e;
    throw offlineError(`GET ${path}`, path);
  }
}

export const jobLog = async (id) => {
  const r = await fetchText(`/jobs/${enc(id)}/log`);
  if (!r.ok) throw new ApiError(`the log of job ${id} could not be read (${r.status})`, { status: r.status });
  return r.text();
};
export const jobEventsUrl = (id) => `${API}/jobs/${enc(id)}/events`;

export const listRecordings = () => getJson('/recordings');
export const startExport = (run, models, saliency = null) => postJson('/recordings', { run, models, saliency });
export const recordingUrl = (file) => `${API}/recordings/${enc(file)}`;
export const listExports = () => getJson('/exports');
export const startFormatExport = (body) => postJson('/exports', body);
export const exportUrl = (name) => `${API}/exports/${enc(name)}`;
export const browseImport = (path) => getJson(`/import/browse?path=${enc(path)}`);
export const previewImport = (path) => getJson(`/import/preview?path=${enc(path)}`);

export const listResults = () => getJson('/results');
export const resultUrl = (name, file) => `${API}/results/${enc(name)}/${enc(file)}`;
export async function getResultText(name, file) {
  const r = await fetchText(`/results/${enc(name)}/${enc(file)}`);
  if (!r.ok) throw new ApiError(`result ${name}/${file} could not be read (${r.status})`, { status: r.status });
  return r.text();
}

export const getViews = () => getJson('/views');
export const selectView = (selection) => postJson('/views/select', selection);

/** Saliency maps of one moment (gradient x input) for `modes` and `outputs` of one model. */
export const getSaliency = (run, frame, model, { modes = [], outputs = [], signal } = {}) =>
  getJson(`/runs/${enc(run)}/saliency/${frame}?model=${enc(model)}&modes=${enc(modes.join(','))}`
    + `&outputs=${enc(outputs.join(','))}`, { signal });

/** A page of the correct-next queue; 202 while predictions compute: `onProgress({model: p})`. */
export function getReviewQueue(run, models, { by = 'disagreement', offset = 0, limit = 20, onProgress, signal } = {}) {
  const path = `/runs/${enc(run)}/review-queue?models=${enc(models.join(','))}&by=${enc(by)}`
    + `&offset=${offset}&limit=${limit}&split=all`;
  return poll(path, { signal, onProgress: onProgress && ((d) => onProgress((d && d.progress) || {})) });
}

export const markReviewed = (run, mark) => postJson(`/runs/${enc(run)}/labels/reviews`, mark);
