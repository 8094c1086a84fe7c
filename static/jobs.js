// The jobs list: status, stage and a progress bar per job, kept live by each unfinished job's
// Server-Sent Events (a Job snapshot per change; the stream closes after the final state), read
// with fetch so the token goes with them, and a slow poll of the list for jobs created
// elsewhere. Cancel and delete buttons per job.

import { request, el, openEvents, ProblemError, FINAL, isStale, jobLabel } from './api.js';

const list = document.getElementById('jobs');
/** Browsers keep few connections per host open; the rest are caught by the poll. */
const MAX_STREAMS = 3;
const POLL_MS = 4000;

const jobs = new Map(); // id -> Job
const streams = new Map(); // id -> {close}
let selected = null;
/** The last listing answered 401: the poll waits for a new token (see `reset`). */
let unauthorized = false;
/** Bumped by `reset`: answers to requests made with the previous token are dropped. */
let generation = 0;
let handlers = { select: () => {}, update: () => {}, deleted: () => {} };

function stream(job) {
  if (FINAL.has(job.status) || streams.has(job.id) || streams.size >= MAX_STREAMS) return;
  const source = openEvents(job.links.events, (type, data) => {
    if (type !== 'job') return;
    const next = JSON.parse(data);
    upsert(next);
    if (FINAL.has(next.status)) close(next.id);
  }, () => {
    // The server ends the stream after the final state; the poll catches anything missed.
    if (streams.get(job.id) === source) streams.delete(job.id);
  });
  streams.set(job.id, source);
}

function close(id) {
  streams.get(id)?.close();
  streams.delete(id);
}

function row(job) {
  const done = FINAL.has(job.status);
  const pct = Math.round(job.progress * 100);
  const progressId = `progress-${job.id}`;
  const select = el('button', {
    type: 'button', class: 'link job-select', 'aria-current': job.id === selected ? 'true' : null,
    title: job.name || job.id, onclick: () => handlers.select(job.id),
  }, jobLabel(job));
  const actions = el('div', { class: 'job-actions' },
    done ? null : el('button', {
      type: 'button', class: 'secondary small', 'aria-label': `Cancel ${jobLabel(job)}`,
      onclick: () => act(job, 'cancel'),
    }, 'Cancel'),
    el('button', {
      type: 'button', class: 'danger small', 'aria-label': `Delete ${jobLabel(job)}`,
      onclick: () => act(job, 'delete'),
    }, 'Delete'));
  return el('li', { class: `job ${job.status}`, dataset: { id: job.id, status: job.status } },
    el('div', { class: 'job-line' }, select, el('span', { class: `badge ${job.status}` }, job.status)),
    el('div', { class: 'job-line' },
      el('label', { for: progressId, class: 'muted stage' }, `stage ${job.stage}`),
      el('progress', { id: progressId, max: 1, value: job.progress, 'aria-valuetext': `${pct} %` }),
      el('span', { class: 'pct' }, `${pct} %`)),
    el('div', { class: 'job-line' },
      el('time', { class: 'muted', datetime: job.created_at }, new Date(job.created_at).toLocaleString()),
      actions));
}

function render() {
  const items = [...jobs.values()].sort((a, b) => b.created_at.localeCompare(a.created_at));
  // Keep keyboard focus on the same control across re-renders.
  const active = document.activeElement;
  const focusKey = active && list.contains(active)
    ? [active.closest('li')?.dataset.id, active.textContent] : null;
  const scrolled = list.scrollTop;
  list.replaceChildren(...(items.length ? items.map(row) : [el('li', { class: 'muted' }, 'No jobs yet.')]));
  list.scrollTop = scrolled;
  if (focusKey) {
    const li = list.querySelector(`li[data-id="${focusKey[0]}"]`);
    [...(li?.querySelectorAll('button') ?? [])].find((b) => b.textContent === focusKey[1])?.focus();
  }
}

function upsert(job) {
  const before = jobs.get(job.id);
  if (isStale(before, job)) return;
  jobs.set(job.id, job);
  render();
  if (!before || before.status !== job.status || before.stage !== job.stage || before.progress !== job.progress) {
    handlers.update(job);
  }
  stream(job);
}

async function act(job, action) {
  try {
    if (action === 'cancel') {
      upsert(await request(`${job.links.self}/cancel`, { method: 'POST' }));
    } else {
      if (!window.confirm(`Delete ${jobLabel(job)} with its inputs and artifacts?`)) return;
      await request(job.links.self, { method: 'DELETE' });
      close(job.id);
      jobs.delete(job.id);
      render();
      handlers.deleted(job.id);
    }
  } catch (e) {
    window.alert(`${action} failed: ${e.message}`);
    refresh();
  }
}

export async function refresh() {
  const mine = generation;
  try {
    const page = await request('/v1/jobs?limit=50');
    if (mine !== generation) return;
    const seen = new Set(page.items.map((j) => j.id));
    for (const id of [...jobs.keys()]) if (!seen.has(id)) { jobs.delete(id); close(id); }
    for (const job of page.items) {
      const before = jobs.get(job.id);
      // An open stream is fresher than the list.
      if (!streams.has(job.id) || !before) upsert(job);
    }
    unauthorized = false;
    render();
  } catch (e) {
    if (mine !== generation) return;
    if (e instanceof ProblemError && e.status === 401) {
      unauthorized = true;
      for (const id of [...jobs.keys()]) { jobs.delete(id); close(id); }
      list.replaceChildren(el('li', { class: 'muted needs-token' }, 'Enter a token above to see your jobs.'));
    } else {
      list.replaceChildren(el('li', { class: 'error' }, `Cannot list jobs: ${e.message}`));
    }
  }
}

/** Another token: forget every job shown and list those of the new caller. */
export function reset() {
  generation++;
  for (const id of [...streams.keys()]) close(id);
  jobs.clear();
  unauthorized = false;
  list.replaceChildren(el('li', { class: 'muted' }, 'loading…'));
  return refresh();
}

/** Whether job `id` is in the list. */
export function has(id) { return jobs.has(id); }

/** A job created by this page: show it at once and follow it. */
export function track(job) { upsert(job); }

export function setSelected(id) { selected = id; render(); }

export function setupJobs(h) {
  handlers = { ...handlers, ...h };
  document.getElementById('refresh').addEventListener('click', refresh);
  refresh();
  setInterval(() => { if (!unauthorized) refresh(); }, POLL_MS);
}
