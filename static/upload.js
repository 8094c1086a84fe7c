// The upload form: a manifest (typed, loaded or dropped) and capture files, each sent as a named
// multipart part; the service's problem details are shown next to the field they name: a JSON
// pointer (`/sensor/range_max_m`) or `manifest` beside the manifest, `frame[1]` beside the second
// file sent as `frame`.

import { request, el, formatBytes, ProblemError } from './api.js';

const form = document.getElementById('upload');
const manifest = document.getElementById('manifest');
const manifestFile = document.getElementById('manifest-file');
const manifestErrors = document.getElementById('manifest-errors');
const captureFiles = document.getElementById('capture-files');
const rowsList = document.getElementById('file-rows');
const formErrors = document.getElementById('form-errors');
const status = document.getElementById('upload-status');
const submit = document.getElementById('submit');

/** The files to send, in order: `{file, part}`. */
let rows = [];

/** The part name a file most likely belongs to. */
export function guessPart(fileName) {
  const name = fileName.toLowerCase();
  if (/^top[._-]/.test(name)) return 'top';
  if (/^bottom[._-]/.test(name)) return 'bottom';
  if (name.endsWith('.wav') || name.startsWith('rir')) return 'rir';
  return 'frame';
}

/** Frames in view order: frame_2 before frame_10. */
function naturalCompare(a, b) {
  return a.name.localeCompare(b.name, undefined, { numeric: true });
}

function renderRows() {
  rowsList.replaceChildren();
  if (rows.length === 0) {
    rowsList.append(el('li', { class: 'muted empty' }, 'No files yet.'));
    return;
  }
  rows.forEach((row, i) => {
    const id = `part-${i}`;
    const errorsId = `part-errors-${i}`;
    const input = el('input', {
      id, type: 'text', value: row.part, list: 'part-names', required: true,
      pattern: '[A-Za-z0-9_-]{1,64}', 'aria-describedby': errorsId, class: 'part-name',
    });
    input.addEventListener('input', () => { row.part = input.value.trim(); });
    const remove = el('button', {
      type: 'button', class: 'secondary small', 'aria-label': `Remove ${row.file.name}`,
      onclick: () => { rows.splice(i, 1); renderRows(); },
    }, 'Remove');
    rowsList.append(el('li', { class: 'file-row', dataset: { index: i } },
      el('span', { class: 'file-name', title: row.file.name }, row.file.name),
      el('span', { class: 'muted file-size' }, formatBytes(row.file.size)),
      el('label', { for: id, class: 'part-label' }, 'part'),
      input,
      remove,
      el('ul', { id: errorsId, class: 'field-errors', 'aria-live': 'polite' })));
  });
}

function addFiles(files) {
  const list = [...files].sort(naturalCompare);
  for (const file of list) {
    if (/manifest.*\.json$/i.test(file.name) || (file.name.endsWith('.json') && !manifest.value.trim())) {
      file.text().then((text) => { manifest.value = text; });
    } else if (file.name.endsWith('.json')) {
      continue; // truth.json and other notes are not capture parts
    } else {
      rows.push({ file, part: guessPart(file.name) });
    }
  }
  renderRows();
}

/** Replace the form's content: manifest text and `[{file, part}]`. */
export function fill(manifestText, files) {
  clearErrors();
  manifest.value = manifestText;
  rows = files;
  renderRows();
}

function clearErrors() {
  manifestErrors.replaceChildren();
  formErrors.replaceChildren();
  manifest.removeAttribute('aria-invalid');
  for (const ul of rowsList.querySelectorAll('.field-errors')) ul.replaceChildren();
  for (const input of rowsList.querySelectorAll('input')) input.removeAttribute('aria-invalid');
}

/** Where an error's field points: the manifest, a file row, or the form as a whole. */
function placeError(field, message) {
  const item = (label) => el('li', {}, label ? el('code', {}, label) : null, label ? ' ' : null, message);
  if (field === 'manifest' || field.startsWith('/')) {
    manifest.setAttribute('aria-invalid', 'true');
    manifestErrors.append(item(field === 'manifest' ? null : field));
    return manifest;
  }
  const m = /^([A-Za-z0-9_-]+)(?:\[(\d+)\])?$/.exec(field);
  if (m) {
    const [, part, k] = m;
    const index = k === undefined ? 0 : Number(k);
    const matching = rows.map((r, i) => [r, i]).filter(([r]) => r.part === part);
    const hit = matching[index] ?? (k === undefined ? matching[0] : undefined);
    if (hit) {
      const i = hit[1];
      document.getElementById(`part-errors-${i}`).append(item(field));
      const input = document.getElementById(`part-${i}`);
      input.setAttribute('aria-invalid', 'true');
      return input;
    }
  }
  formErrors.append(el('p', {}, el('code', {}, field), ' ', message));
  return null;
}

/** Where JSON pointer `pointer` most likely is in the manifest text: `[start, end]` of its key. */
function locate(text, pointer) {
  let at = 0;
  let found = null;
  for (const segment of pointer.split('/').slice(1).map((s) => s.replace(/~1/g, '/').replace(/~0/g, '~'))) {
    if (/^\d+$/.test(segment)) continue;
    const i = text.indexOf(JSON.stringify(segment), at);
    if (i < 0) break;
    found = [i, i + JSON.stringify(segment).length];
    at = found[1];
  }
  return found;
}

/** The height, in px, of `textarea`'s text before `index`, as laid out (long lines wrap). */
function offsetOf(textarea, index) {
  const style = getComputedStyle(textarea);
  const mirror = el('div', { 'aria-hidden': 'true' }, textarea.value.slice(0, index));
  Object.assign(mirror.style, {
    position: 'absolute', visibility: 'hidden', top: '0', left: '-9999px',
    whiteSpace: 'pre-wrap', overflowWrap: 'break-word', boxSizing: 'border-box',
    width: `${textarea.clientWidth}px`, font: style.font, lineHeight: style.lineHeight,
    padding: style.padding, letterSpacing: style.letterSpacing, tabSize: style.tabSize,
  });
  document.body.append(mirror);
  const height = mirror.scrollHeight;
  mirror.remove();
  return height;
}

function showProblem(problem) {
  clearErrors();
  const errors = problem.errors?.length ? problem.errors : [{ field: '', message: problem.detail || problem.title }];
  formErrors.append(el('p', { class: 'problem-title' }, `${problem.status ?? ''} ${problem.title ?? 'The upload was refused'}`.trim()));
  if (errors.some((e) => e.field)) formErrors.append(el('p', {}, 'Each problem is shown next to the field it names.'));
  let first = null;
  for (const { field, message } of errors) {
    const target = field ? placeError(field, message) : (formErrors.append(el('p', {}, message)), null);
    first ??= target;
  }
  first?.focus();
  const pointer = errors.find((e) => e.field?.startsWith('/'))?.field;
  const span = first === manifest && pointer ? locate(manifest.value, pointer) : null;
  if (span) {
    manifest.setSelectionRange(span[0], span[1]);
    // Bring the key into view (a textarea does not scroll to a selection set by script).
    manifest.scrollTop = Math.max(0, offsetOf(manifest, span[0]) - manifest.clientHeight / 3);
  }
}

async function onSubmit(event, onCreated) {
  event.preventDefault();
  clearErrors();
  const data = new FormData();
  data.append('manifest', new Blob([manifest.value], { type: 'application/json' }), 'manifest.json');
  for (const row of rows) data.append(row.part, row.file, row.file.name);
  submit.disabled = true;
  status.textContent = 'Uploading…';
  try {
    const job = await request('/v1/jobs', { method: 'POST', body: data });
    status.textContent = `Accepted: job ${job.id.slice(0, 8)}…`;
    onCreated(job);
  } catch (e) {
    status.textContent = '';
    if (e instanceof ProblemError) showProblem(e.problem);
    else showProblem({ title: 'The upload failed', detail: String(e), errors: [] });
  } finally {
    submit.disabled = false;
  }
}

/** Wire the form; `onCreated(job)` is called with each accepted job. */
export function setupUpload(onCreated) {
  renderRows();
  form.addEventListener('submit', (e) => onSubmit(e, onCreated));
  form.addEventListener('reset', () => { rows = []; clearErrors(); status.textContent = ''; setTimeout(renderRows); });
  manifestFile.addEventListener('change', async () => {
    const [file] = manifestFile.files;
    if (file) manifest.value = await file.text();
    manifestFile.value = '';
  });
  captureFiles.addEventListener('change', () => {
    addFiles(captureFiles.files);
    captureFiles.value = '';
  });
  for (const type of ['dragenter', 'dragover']) {
    form.addEventListener(type, (e) => { e.preventDefault(); form.classList.add('dragging'); });
  }
  form.addEventListener('dragleave', (e) => { if (!form.contains(e.relatedTarget)) form.classList.remove('dragging'); });
  form.addEventListener('drop', (e) => {
    e.preventDefault();
    form.classList.remove('dragging');
    if (e.dataTransfer?.files?.length) addFiles(e.dataTransfer.files);
  });
}
