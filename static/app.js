// The preview page: wires the upload form, the jobs list and the job view together, lists the
// built-in examples (downloads, "load into the form", "try a demo"), and keeps the selected job
// in the URL (`#job=<id>`). With auth on, the token control in the header sets the bearer token
// every `/v1` request carries (kept in sessionStorage for this tab), and any 401 brings up a
// prompt beside it.

import {
  request, apiFetch, download, el, formatBytes, ProblemError, token, setToken, onAuth,
} from './api.js';
import { setupUpload, fill } from './upload.js';
import { setupJobs, track, setSelected, has, reset as resetJobs } from './jobs.js';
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
    else if (e instanceof ProblemError && e.status === 401) {
      document.getElementById('job-body').replaceChildren(el('p', { class: 'muted' }, 'Enter a token above to see this job.'));
    } else document.getElementById('job-body').replaceChildren(el('p', { class: 'error' }, e.message));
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
      const response = await apiFetch(f.href);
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
    if (e instanceof ProblemError && e.status === 401) {
      buttons.replaceChildren(el('span', { class: 'muted' }, 'Enter a token to try a demo.'));
      listing.replaceChildren(el('p', { class: 'muted' }, 'Enter a token above to see the example captures.'));
    } else {
      buttons.replaceChildren(el('span', { class: 'error' }, `No examples: ${e.message}`));
      listing.replaceChildren();
    }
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

// The token control.
const tokenForm = document.getElementById('token-form');
const tokenInput = document.getElementById('token');
const tokenStatus = document.getElementById('token-status');
const forget = document.getElementById('token-forget');
/** Set while a token just entered is being tried: a 401 then puts the focus back in the field. */
let trying = false;

function say(text, kind = '') {
  tokenStatus.textContent = text;
  tokenStatus.className = `token-status ${kind}`.trim();
}

function showTokenState() {
  const set = Boolean(token());
  forget.disabled = !set;
  tokenInput.placeholder = set ? 'a token is set for this tab' : 'if the service asks for one';
}

onAuth((event) => {
  showTokenState();
  if (event.type !== 'unauthorized') return;
  if (event.sent) {
    say('This token was not accepted (401): check it and enter it again.', 'prompt');
  } else {
    say('This service needs a token: enter yours here and press “Use token”.', 'prompt');
  }
  if (trying) { trying = false; tokenInput.focus(); }
});

/** After a token change: list the new caller's jobs and examples, show the job again if it is theirs. */
async function reload() {
  const id = selected;
  if (id) deselect();
  document.getElementById('demo-status').textContent = '';
  setupExamples();
  // Show the job again only if the new caller has it (another token's jobs are not theirs).
  resetJobs().then(() => { if (id && has(id) && !selected) select(id, { focus: false }); });
  try {
    await request('/v1/info');
    if (token()) say('Token in use: the service accepted it.', 'ok');
    else say('');
  } catch (e) {
    if (!(e instanceof ProblemError && e.status === 401)) say(`The service did not answer: ${e.message}`);
  } finally {
    trying = false;
  }
}

tokenForm.addEventListener('submit', (e) => {
  e.preventDefault();
  const value = tokenInput.value.trim();
  if (!value) { say('Type a token first.', 'prompt'); tokenInput.focus(); return; }
  tokenInput.value = '';
  trying = true;
  say('Trying the token…');
  setToken(value);
  reload();
});
forget.addEventListener('click', () => {
  setToken('');
  say('Token forgotten.');
  tokenInput.focus();
  reload();
});
showTokenState();
if (token()) say('Using the token kept for this tab.', 'ok');

// Downloads from the API carry the token: with one set, the link is fetched and saved as a Blob.
document.addEventListener('click', (e) => {
  const a = e.target.closest?.('a[download]');
  if (!a || !token() || e.defaultPrevented) return;
  const url = new URL(a.href, location.href);
  if (url.origin !== location.origin || !url.pathname.startsWith('/v1/')) return;
  e.preventDefault();
  download(url.href, a.getAttribute('download') || '').catch((error) => {
    document.getElementById('demo-status').textContent = `The download failed: ${error.message}`;
  });
});

setupUpload(created);
setupJobs({
  select: (id) => select(id),
  update: (job) => { if (job.id === selected) showJob(job); },
  deleted: (id) => { if (id === selected) deselect(); },
});
setupExamples();
const initial = /^#job=([0-9a-f-]+)$/.exec(location.hash);
if (initial) select(initial[1], { focus: false });
