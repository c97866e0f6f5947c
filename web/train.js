// Training from the page: kind, epochs, name; a live progress bar, the loss curves per epoch,
// Cancel. Each epoch the trainer writes its checkpoint with the history so far, so the curves
// come from the job's result when the trainer reports it, else from the checkpoint's metadata.
// When the job succeeds the new model is listed (and ticked) in Compare.

import { listModels, startJob } from './api.js';
import { guarded, showError } from './errors.js';
import { checkForm, watchForm } from './form-check.js';
import { announce, followJob, jobCard } from './jobs.js';
import { refreshModels } from './compare.js';
import { lineChart } from './charts.js';
import { state, subscribe, update } from './state.js';

let root;

export class TrainFormError extends Error {
  constructor(message) {
    super(message);
    this.name = 'TrainFormError';
  }
}

/** The job's parameters, after every field was checked (each bad one is said beside it). */
function readForm(form) {
  const problems = checkForm(form);
  if (problems.length) {
    throw new TrainFormError(problems.length === 1 ? problems[0].problem : `${problems.length} fields need fixing: ${problems.map((p) => p.problem).join('; ')}`);
  }
  const data = new FormData(form);
  const epochs = Number.parseInt(data.get('epochs'), 10);
  const kind = String(data.get('kind'));
  const name = String(data.get('name') || '').trim() || `${kind}_${new Date().toISOString().slice(11, 19).replace(/:/g, '')}`;
  const params = { kind, epochs, name, fresh: true };
  // empty optional fields take the trainer's defaults (their placeholders say which)
  for (const key of ['moments_per_epoch', 'batch_size', 'segment_frames']) {
    const text = String(data.get(key) || '').trim();
    if (text) params[key] = Number.parseInt(text, 10);
  }
  params.lr = Number.parseFloat(data.get('lr')); // the paper's Adadelta default is 1.0; short trainings need a smaller step
  params.output_init = String(data.get('output_init') || 'mean');
  const runs = data.getAll('runs');
  const offered = form.querySelectorAll('input[name="runs"]').length;
  if (offered && !runs.length) throw new TrainFormError('tick at least one run to train on');
  if (runs.length && runs.length < offered) params.runs = runs;
  const modes = data.getAll('modes');
  if (!modes.length) throw new TrainFormError('tick at least one behavioral mode to train on');
  params.modes = modes.join(',');
  return params;
}

/** Epoch records: [{epoch, train_loss, val_loss}], from the job result or the checkpoint. */
async function history(job) {
  const h = job.result && (job.result.history || job.result.losses);
  if (Array.isArray(h)) return h;
  const models = await listModels(); // the list, not /models/{name}: no 404 before epoch 1
  const model = models.find((m) => m.name === job.params.name);
  return (model && model.meta && model.meta.history) || [];
}

function drawCurves(box, records) {
  const series = [
    { name: 'training loss', color: '#3f7fe0', points: records.map((r) => [r.epoch, r.train_loss]) },
    { name: 'validation loss', color: '#e0932b', points: records.map((r) => [r.epoch, r.val_loss]) },
  ];
  box.replaceChildren(lineChart(series, { xLabel: 'epoch', yLabel: 'MSE', width: 320, height: 150 }));
  box.dataset.epochs = String(records.length);
}

async function start(e) {
  e.preventDefault();
  let params;
  try {
    params = readForm(e.target);
  } catch (err) {
    if (!(err instanceof TrainFormError)) throw err;
    showError(err, 'starting a training'); // and each field problem is said beside its field
    return;
  }
  const button = e.target.querySelector('button[type="submit"]');
  button.disabled = true;
  const job = await guarded('starting a training', () => startJob('train', params));
  button.disabled = false;
  if (!job) return;
  const list = root.querySelector('[data-train-jobs]');
  const card = jobCard(list, job, `train ${params.name} (${params.kind}, ${params.epochs} epochs)`);
  const curves = document.createElement('div');
  curves.className = 'loss-curves';
  curves.dataset.lossCurves = job.id;
  card.element.append(curves);
  let lastEpochs = -1;
  let polling = false;
  const refreshCurves = async (j) => {
    if (polling) return;
    polling = true;
    try {
      const records = await history(j);
      if (records.length !== lastEpochs) {
        lastEpochs = records.length;
        drawCurves(curves, records);
      }
    } catch (err) {
      showError(err, 'reading the loss curves');
    } finally {
      polling = false;
    }
  };
  const final = await followJob(job.id, (j) => { card.update(j); refreshCurves(j); });
  await refreshCurves(final);
  if (announce(final, `training ${params.name}`)) {
    await guarded('listing the models', refreshModels);
    if (!state.chosen.includes(params.name) && state.models.some((m) => m.name === params.name)) {
      update({ chosen: [...state.chosen, params.name].slice(-8) });
    }
  }
}

export function initTrain(el) {
  root = el;
  const form = root.querySelector('form');
  form.addEventListener('submit', start);
  watchForm(form);
  subscribe('runs', () => {
    const usable = state.runs.filter((r) => !r.error);
    root.querySelector('[data-train-runs]').textContent = usable.length
      ? `${usable.length} readable runs in the workspace; untick those to leave out`
      : 'the workspace has no readable runs to train on';
    const box = root.querySelector('[data-train-run-choice]');
    box.querySelectorAll('label').forEach((l) => l.remove());
    for (const r of usable) {
      const label = document.createElement('label');
      label.className = 'inline';
      const input = document.createElement('input');
      Object.assign(input, { type: 'checkbox', name: 'runs', value: r.name, checked: true });
      label.append(input, ` ${r.name}`);
      box.append(label);
    }
  });
}

// the Drive tab's DAgger job card draws its training curve the same way (web/drive.js)
export { history as trainingHistory, drawCurves as drawTrainingCurves };
