// The preview page: wires the upload form, the jobs list and the job view together, lists the
// built-in examples (downloads, "load into the form", "try a demo"), and keeps the selected job
// in the URL (`#job=<id>`).

import { request, el, formatBytes, ProblemError } from './api.js';
import { setupUpload, fill } from './upload.js';
import { setupJobs, track, setSelected } from './jobs.js';
import { showJob, showNothing } from './jobview.js';

let selected = null;

async function select(id, { focus = true } = {}) {
  selected = id;
  setSelected(id);
  if (location.hash !== `#job=${id}`) history.replaceState(null, '', `#job=${id}`);
  try {
    await showJob(await request(`/v1/jobs/${id}`));
    if (focus) document.getElementById('job-view').focus({ preventScroll: false });
  } catch (e) {
    if (e instanceof ProblemError && e.status === 404) deselect();
    else document.getElementById('job-body').replaceChildren(el('p', { class: 'error' }, e.message));
  }
}

function deselect() {
  selected = null;
  setSelected(null);
  history.replaceState(null, '', location.pathname);
  showNothing();
}

function created(job, { focus = false } = {}) {
  track(job);
  select(job.id, { focus });
}

async function runDemo(example, button) {
  const status = document.getElementById('demo-status');
  button.disabled = true;
  status.textContent = `Synthesising ${example.name} and starting its job…`;
  try {
    const job = await request(example.links.jobs, { method: 'POST' });
    status.textContent = `Demo job started from ${example.name}.`;
    created(job, { focus: true });
  } catch (e) {
    status.textContent = `The demo could not start: ${e.message}`;
  } finally {
    button.disabled = false;
  }
}

async function loadIntoForm(example, button) {
  button.disabled = true;
  try {
    const files = example.files.filter((f) => f.part);
    const blobs = await Promise.all(files.map(async (f) => {
      const response = await fetch(f.href);
      if (!response.ok) throw new Error(`${f.name}: HTTP ${response.status}`);
      return [f, await response.blob()];
    }));
    const manifest = blobs.find(([f]) => f.part === 'manifest');
    const rows = blobs.filter(([f]) => f.part !== 'manifest')
      .map(([f, blob]) => ({ file: new File([blob], f.name, { type: f.media_type }), part: f.part }));
    fill(manifest ? await manifest[1].text() : '', rows);
    document.getElementById('manifest').focus();
  } catch (e) {
    document.getElementById('demo-status').textContent = `Cannot load ${example.name}: ${e.message}`;
  } finally {
    button.disabled = false;
  }
}

async function setupExamples() {
  const buttons = document.getElementById('demo-buttons');
  const listing = document.getElementById('examples');
  let examples;
  try {
    examples = await request('/v1/examples');
  } catch (e) {
    buttons.replaceChildren(el('span', { class: 'error' }, `No examples: ${e.message}`));
    listing.replaceChildren();
    return;
  }
  buttons.replaceChildren(...examples.map((example) => {
    const button = el('button', {
      type: 'button', class: 'demo-button', dataset: { example: example.name }, title: example.title,
    }, `Try a demo: ${example.kind}`);
    button.addEventListener('click', () => runDemo(example, button));
    return button;
  }));
  listing.replaceChildren(el('ul', { class: 'examples' }, examples.map((example) => {
    const load = el('button', { type: 'button', class: 'secondary small' }, 'Load into the form');
    load.addEventListener('click', () => loadIntoForm(example, load));
    return el('li', {},
      el('p', {}, el('strong', {}, example.name), ' ', el('span', { class: 'muted' }, example.title)),
      el('p', { class: 'row' }, load,
        el('span', { class: 'files' }, example.files.map((f) => el('a', {
          href: f.href, download: f.name, title: `${f.media_type}, ${formatBytes(f.bytes)}${f.part ? `, part ${f.part}` : ''}`,
        }, f.name)))));
  })));
}

setupUpload(created);
setupJobs({
  select: (id) => select(id),
  update: (job) => { if (job.id === selected) showJob(job); },
  deleted: (id) => { if (id === selected) deselect(); },
});
setupExamples();
const initial = /^#job=([0-9a-f-]+)$/.exec(location.hash);
if (initial) select(initial[1], { focus: false });
