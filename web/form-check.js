// Every field of a form is checked before anything is sent, and a bad one is said beside it
// (like the Drive form's World field): never a value dropped for a default without a word.
// `fieldProblem` is pure (Node's tests run it); `checkForm` reads the fields' own attributes
// (type, min, max, step, required, pattern) so the limits are written once, in index.html.

/**
 * What is wrong with one field's text, or null. spec: {label, type, min, max, integer, required,
 * pattern, patternHint, badInput}; `badInput` is the browser's word that a number box holds no number.
 */
export function fieldProblem(spec, raw) {
  const text = String(raw ?? '').trim();
  const label = spec.label || 'this field';
  if (spec.badInput) return `${label}: not a number`;
  if (!text) return spec.required ? `${label} is needed` : null;
  if (spec.type === 'number') {
    const v = Number(text);
    if (!Number.isFinite(v)) return `${label}: “${text}” is not a number`;
    const range = rangeText(spec);
    if (spec.integer && !Number.isInteger(v)) return `${label} must be a whole number${range}, not ${text}`;
    if ((spec.min !== null && spec.min !== undefined && v < spec.min)
      || (spec.max !== null && spec.max !== undefined && v > spec.max)) {
      return `${label} must be ${spec.integer ? 'a whole number' : 'a number'}${range}, not ${text}`;
    }
  }
  if (spec.atLeast && Number(text) < spec.atLeast.value) {
    return `${label} must be at least ${spec.atLeast.what} (${spec.atLeast.value}), not ${text}: ${spec.atLeast.why}`;
  }
  if (spec.pattern && !new RegExp(`^(?:${spec.pattern})$`).test(text)) {
    return `${label}: “${text}” — ${spec.patternHint || 'not allowed here'}`;
  }
  return null;
}

function rangeText({ min, max }) {
  const has = (x) => x !== null && x !== undefined;
  if (has(min) && has(max)) return ` from ${min} to ${max}`;
  if (has(min)) return ` of at least ${min}`;
  if (has(max)) return ` of at most ${max}`;
  return '';
}

const num = (s) => (s === null || s === '' ? null : Number(s));

/** The label a person sees for an input: its <label>'s own text, without the input's. */
function labelOf(input) {
  const label = input.closest('label');
  if (!label) return input.name;
  const text = [...label.childNodes].filter((n) => n.nodeType === 3).map((n) => n.textContent).join(' ');
  return text.replace(/\s+/g, ' ').trim() || input.name;
}

function specOf(input) {
  return {
    label: labelOf(input),
    type: input.type,
    min: num(input.getAttribute('min')),
    max: num(input.getAttribute('max')),
    integer: input.type === 'number' && input.getAttribute('step') !== 'any',
    required: input.required,
    pattern: input.getAttribute('pattern'),
    patternHint: input.dataset.patternHint,
    badInput: Boolean(input.validity && input.validity.badInput),
    atLeast: batchFloor(input),
  };
}

/**
 * The server's rule that spans two fields (GET /jobs/rules): moments per epoch at least the
 * batch size, the form's own batch field when filled, else the command's default batch size
 * (`data-batch-default`, set from the rules). Null where the rule does not apply.
 */
function batchFloor(input) {
  const fallback = Number(input.dataset.batchDefault);
  if (!(fallback > 0)) return null;
  const field = input.form && input.form.elements.namedItem('batch_size');
  const typed = field ? Number.parseInt(field.value, 10) : NaN;
  const value = typed > 0 ? typed : fallback;
  return { value, what: 'the batch size', why: 'an epoch needs at least one whole batch' };
}

/** Mark each form's `moments_per_epoch` with its job kind's default batch size (the rules). */
export function applyJobRules(rules, forms) {
  for (const [kind, form] of Object.entries(forms)) {
    const batch = rules.batch_size_default[kind];
    const input = form && form.querySelector('input[name="moments_per_epoch"]');
    if (input && batch) input.dataset.batchDefault = String(batch);
  }
}

function messageFor(input) {
  const label = input.closest('label') || input;
  let p = label.nextElementSibling;
  if (!p || !p.matches('.field-error')) {
    p = document.createElement('p');
    p.className = 'field-error error-text';
    p.dataset.fieldError = input.name;
    label.after(p);
  }
  return p;
}

/**
 * Check every text and number field of `form`, saying each problem beside its field; the first
 * bad field gets the focus (and is shown: a closed <details> opens). Returns the problems.
 */
export function checkForm(form) {
  const problems = [];
  for (const input of form.querySelectorAll('input[type="number"], input[type="text"]')) {
    if (input.disabled) continue;
    const problem = fieldProblem(specOf(input), input.value);
    const p = messageFor(input);
    p.textContent = problem || '';
    p.hidden = !problem;
    if (problem) {
      input.setAttribute('aria-invalid', 'true');
      problems.push({ input, problem });
    } else {
      input.removeAttribute('aria-invalid');
    }
  }
  if (problems.length) {
    const first = problems[0].input;
    const details = first.closest('details');
    if (details) details.open = true;
    first.focus();
  }
  form.dataset.invalid = String(problems.length);
  return problems;
}

/** Clear a field's message as soon as it is edited. */
export function watchForm(form) {
  form.addEventListener('input', (e) => {
    const input = e.target;
    if (!input.matches || !input.matches('input')) return;
    input.removeAttribute('aria-invalid');
    const label = input.closest('label') || input;
    const p = label.nextElementSibling;
    if (p && p.matches('.field-error')) { p.textContent = ''; p.hidden = true; }
  });
}
