// One job's view: its state, the model in the 3D viewer with a toggle per element type and the
// picked element's extras, the evaluation table when the result has one, the result JSON and
// model for download, and the artifacts as a gallery (images as thumbnails, the rest as links).
// With a token set, thumbnails are fetched with it and shown from object URLs, revoked when the
// view is replaced; downloads go through `app.js`'s click handler for the same reason.

import { request, fetchBlob, token, el, formatBytes, isStale, jobLabel } from './api.js';
import { Viewer } from './viewer.js';

const body = document.getElementById('job-body');
const heading = document.getElementById('job-heading');
let current = null; // { id, status, job, viewer, urls }

/** Let go of what view `view` holds: its WebGL context and its object URLs. */
function release(view) {
  view?.viewer?.dispose();
  for (const url of view?.urls ?? []) URL.revokeObjectURL(url);
  if (view) view.urls = [];
}

export function showNothing() {
  release(current);
  current = null;
  heading.textContent = 'Job';
  body.replaceChildren(el('p', { class: 'muted' }, 'Pick a job from the list, submit one, or try a demo.'));
}

/** Show job `job` (a Job object); called again on every change of that job. */
export async function showJob(job) {
  if (isStale(current?.job, job)) return;
  if (current?.id === job.id && current.status === job.status) {
    current.job = job;
    updateState(job);
    return;
  }
  release(current);
  current = { id: job.id, status: job.status, job, viewer: null, urls: [] };
  heading.textContent = jobLabel(job);
  body.replaceChildren(stateBlock(job));
  updateState(job);
  if (job.status === 'succeeded') await showOutputs(job, current);
  else if (job.status === 'failed' && job.error) body.append(problemBlock(job.error));
}

function stateBlock(job) {
  return el('div', { class: 'job-state' },
    el('p', { class: 'job-name' }, job.name ?? ''),
    el('dl', { class: 'facts' },
      el('dt', {}, 'id'), el('dd', {}, el('code', {}, job.id)),
      el('dt', {}, 'status'), el('dd', {}, el('span', { class: 'badge', id: 'view-status' })),
      el('dt', {}, 'stage'), el('dd', { id: 'view-stage' }),
      el('dt', {}, 'progress'), el('dd', {}, el('progress', { id: 'view-progress', max: 1, 'aria-label': 'progress' }), ' ', el('span', { id: 'view-pct' }))));
}

function updateState(job) {
  const status = document.getElementById('view-status');
  if (!status) return;
  status.textContent = job.status;
  status.className = `badge ${job.status}`;
  document.getElementById('view-stage').textContent = job.stage;
  document.getElementById('view-progress').value = job.progress;
  document.getElementById('view-pct').textContent = `${Math.round(job.progress * 100)} %`;
}

function problemBlock(problem) {
  return el('div', { class: 'form-errors' },
    el('p', { class: 'problem-title' }, problem.title),
    el('p', {}, problem.detail),
    el('ul', {}, (problem.errors ?? []).map((e) => el('li', {}, el('code', {}, e.field), ' ', e.message))));
}

async function showOutputs(job, mine) {
  const links = job.links;
  const downloads = el('p', { class: 'row downloads' },
    el('a', { class: 'button secondary', href: links.result, download: `result-${job.id}.json` }, 'Download result JSON'),
    el('a', { class: 'button secondary', href: links.model, download: `model-${job.id}.glb` }, 'Download model.glb'));
  const stage = el('div', { class: 'viewer', id: 'viewer' });
  const toggles = el('fieldset', { class: 'toggles', id: 'toggles' }, el('legend', {}, 'Show'));
  const fit = el('button', { type: 'button', class: 'secondary small', id: 'fit' }, 'Fit view');
  const picked = el('div', { class: 'picked', id: 'picked', 'aria-live': 'polite' },
    el('p', { class: 'muted' }, 'Click an element in the model to see its details.'));
  const evaluation = el('div', { id: 'evaluation' });
  const plan = el('div', { id: 'floor-plan' });
  const gallery = el('div', { id: 'artifacts' }, el('p', { class: 'muted' }, 'loading artifacts…'));
  body.append(downloads,
    el('div', { class: 'viewer-wrap' },
      el('div', {}, stage, el('p', { class: 'help' },
        'Drag to orbit, right-drag to pan, scroll to zoom, click an element for its details. With the model focused: arrows pan, Shift+arrows orbit, + and − zoom, Esc clears the selection.')),
      el('div', { class: 'viewer-side' }, toggles, fit, picked)),
    plan,
    el('h3', {}, 'Evaluation against the truth'), evaluation,
    el('h3', {}, 'Artifacts'), gallery);

  const viewer = new Viewer(stage);
  mine.viewer = viewer;
  viewer.onPick = (element) => showPicked(picked, element);
  fit.addEventListener('click', () => viewer.fit());
  const [model, result, artifacts] = await Promise.allSettled([
    viewer.load(links.model), request(links.result), request(links.artifacts)]);
  if (current !== mine) return;
  if (model.status === 'fulfilled') {
    for (const [prefix, label, count] of viewer.types()) {
      const id = `toggle-${prefix}`;
      toggles.append(el('div', { class: 'toggle' },
        el('input', {
          type: 'checkbox', id, checked: count > 0, disabled: count === 0, dataset: { prefix },
          onchange: (e) => viewer.setVisible(prefix, e.target.checked),
        }),
        el('label', { for: id }, `${label} `, el('span', { class: 'muted' }, `(${count})`))));
    }
    stage.dataset.loaded = 'true';
  } else {
    stage.replaceChildren(el('p', { class: 'error' }, `Cannot show the model: ${model.reason?.message ?? model.reason}`));
  }
  evaluation.replaceChildren(result.status === 'fulfilled'
    ? evaluationBlock(result.value.evaluation)
    : el('p', { class: 'error' }, `Cannot load the result: ${result.reason.message}`));
  if (artifacts.status === 'fulfilled') plan.replaceChildren(...floorPlanBlock(job, artifacts.value, mine));
  gallery.replaceChildren(artifacts.status === 'fulfilled'
    ? artifactsBlock(job, artifacts.value, mine)
    : el('p', { class: 'error' }, `Cannot list the artifacts: ${artifacts.reason.message}`));
}

function showPicked(panel, element) {
  if (!element) {
    panel.replaceChildren(el('p', { class: 'muted' }, 'Click an element in the model to see its details.'));
    return;
  }
  const extras = element.extras ?? {};
  const rows = Object.entries(extras).filter(([k, v]) => !(k === 'name' && v === element.name)).map(([k, v]) => [el('dt', {}, k), el('dd', {}, formatValue(k, v))]);
  panel.replaceChildren(el('h4', {}, element.name),
    rows.length ? el('dl', { class: 'extras' }, rows) : el('p', { class: 'muted' }, 'No details.'));
}

/** Numbers with units in their names: metres to the millimetre, degrees to 0.1°. */
function formatNumber(key, v) {
  if (!Number.isFinite(v)) return String(v);
  if (Number.isInteger(v)) return String(v);
  if (/_m$/.test(key)) return v.toFixed(4);
  if (/_deg$/.test(key)) return v.toFixed(1);
  return Math.abs(v) >= 100 ? v.toFixed(1) : v.toPrecision(4);
}

function formatValue(key, v) {
  if (v === null || v === undefined) return '—';
  if (typeof v === 'number') return formatNumber(key, v);
  if (typeof v === 'boolean') return v ? 'yes' : 'no';
  if (Array.isArray(v)) {
    if (v.every((x) => typeof x === 'number')) return `[${v.map((x) => formatNumber(key, x)).join(', ')}]`;
    if (v.every((x) => typeof x !== 'object' || x === null)) return v.length ? v.join(', ') : '—';
    if (v.every((x) => Array.isArray(x) && x.every((y) => typeof y === 'number'))) {
      return v.map((x) => `[${x.map((y) => formatNumber(key, y)).join(', ')}]`).join(' ');
    }
  }
  if (typeof v === 'object') return JSON.stringify(v);
  return String(v);
}

/** The evaluation, whatever the kind: scalars as facts, lists and maps of records as tables. */
function evaluationBlock(evaluation) {
  if (!evaluation) return el('p', { class: 'muted' }, 'No evaluation: the manifest carried no truth.');
  const facts = [];
  const tables = [];
  for (const [key, value] of Object.entries(evaluation)) {
    const records = Array.isArray(value) ? value.map((r, i) => [i, r]) : (value && typeof value === 'object' ? Object.entries(value) : null);
    if (records && records.length && records.every(([, r]) => r && typeof r === 'object' && !Array.isArray(r))) {
      tables.push(recordTable(key, records, !Array.isArray(value)));
    } else {
      facts.push(el('dt', {}, key), el('dd', {}, formatValue(key, value)));
    }
  }
  return el('div', { class: 'evaluation' }, facts.length ? el('dl', { class: 'facts' }, facts) : null, tables);
}

function recordTable(caption, records, keyed) {
  const columns = [...new Set(records.flatMap(([, r]) => Object.keys(r)))];
  return el('div', { class: 'table-wrap' }, el('table', {},
    el('caption', {}, caption),
    el('thead', {}, el('tr', {}, keyed ? el('th', { scope: 'col' }, '') : null, columns.map((c) => el('th', { scope: 'col' }, c)))),
    el('tbody', {}, records.map(([k, r]) => el('tr', {},
      keyed ? el('th', { scope: 'row' }, k) : null,
      columns.map((c) => el('td', {}, formatValue(c, r[c]))))))));
}

/** Show the image at `href` in `img` (and open it from `link`) through an object URL of view `mine`. */
async function thumbnail(href, img, link, mine) {
  try {
    const url = URL.createObjectURL(await fetchBlob(href));
    if (current !== mine) { URL.revokeObjectURL(url); return; }
    mine.urls.push(url);
    img.src = url;
    link.href = url;
  } catch (e) {
    img.replaceWith(el('span', { class: 'error' }, `${img.alt}: ${e.message}`));
  }
}

// A room job's floor plan (the result seen from above), large, with the legend of its colours.
function floorPlanBlock(job, artifacts, mine) {
  const a = artifacts.find((x) => x.name === 'floor_plan.png');
  if (!a) return [];
  const href = `${job.links.artifacts}/floor_plan.png`;
  const viaFetch = Boolean(token());
  const img = el('img', { src: viaFetch ? null : href, alt: 'floor plan: the result seen from above', class: 'floor-plan' });
  const link = el('a', { href, target: '_blank', rel: 'noopener' }, img);
  if (viaFetch) thumbnail(href, img, link, mine);
  return [el('h3', {}, 'Floor plan'),
    el('figure', { class: 'floor-plan' }, link,
      el('figcaption', { class: 'muted' },
        'Seen from above, +x right, +y up, grid 1 m. Walls: green seen, orange heard, purple both, grey placed; dark lines object planes, tan cuboids; black camera, blue array, red loudspeaker, orange dots reflection points.'))];
}

function artifactsBlock(job, artifacts, mine) {
  const images = artifacts.filter((a) => a.media_type.startsWith('image/'));
  const others = artifacts.filter((a) => !a.media_type.startsWith('image/'));
  const href = (a) => `${job.links.artifacts}/${encodeURIComponent(a.name)}`;
  const viaFetch = Boolean(token());
  const figure = (a) => {
    const img = el('img', { src: viaFetch ? null : href(a), alt: `${a.name} (${a.stage})`, loading: 'lazy' });
    const link = el('a', { href: href(a), target: '_blank', rel: 'noopener' }, img);
    if (viaFetch) thumbnail(href(a), img, link, mine);
    return el('figure', {}, link,
      el('figcaption', {}, el('span', {}, a.name), el('span', { class: 'muted' }, ` ${a.stage} · ${formatBytes(a.bytes)}`)));
  };
  return el('div', {},
    images.length ? el('ul', { class: 'gallery' }, images.map((a) => el('li', {}, figure(a)))) : null,
    others.length ? el('ul', { class: 'downloads-list' }, others.map((a) => el('li', {},
      el('a', { href: href(a), download: a.name }, a.name),
      el('span', { class: 'muted' }, ` ${a.media_type} · ${a.stage} · ${formatBytes(a.bytes)}`)))) : null,
    artifacts.length ? null : el('p', { class: 'muted' }, 'No artifacts.'));
}
