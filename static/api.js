// Talking to the service: JSON requests whose errors arrive as RFC 9457 problems, the bearer
// token every `/v1` request carries when one is set (kept in sessionStorage, never in a URL),
// Server-Sent Events read with fetch (EventSource cannot send headers), and small DOM helpers
// shared by the page's modules.

const TOKEN_KEY = 'avrecon.token';
let memoryToken = ''; // when sessionStorage is unavailable
const authListeners = new Set();

/** The token set on this page ('' for none). */
export function token() {
  try { return sessionStorage.getItem(TOKEN_KEY) ?? ''; } catch { return memoryToken; }
}

/** Set (or, with '', forget) the token; listeners hear `{type: 'token'}`. */
export function setToken(value) {
  const t = (value ?? '').trim();
  memoryToken = t;
  try {
    if (t) sessionStorage.setItem(TOKEN_KEY, t); else sessionStorage.removeItem(TOKEN_KEY);
  } catch { /* memoryToken holds it */ }
  notify({ type: 'token', token: t });
}

/**
 * `listener({type: 'token'})` on every token change, `listener({type: 'unauthorized', sent,
 * problem})` on every 401 answer (`sent`: whether a token went with the request).
 */
export function onAuth(listener) { authListeners.add(listener); }

function notify(event) { for (const listener of authListeners) listener(event); }

/** Whether `url` is one of the service's own API paths (the only ones that get the token). */
function isApi(url) {
  const u = new URL(url, location.href);
  return u.origin === location.origin && (u.pathname === '/v1' || u.pathname.startsWith('/v1/'));
}

/** fetch with `Authorization: Bearer …` on `/v1` requests when a token is set; reports 401s. */
export async function apiFetch(url, options = {}) {
  const headers = new Headers(options.headers ?? {});
  const t = token();
  const sent = Boolean(t) && isApi(url);
  if (sent) headers.set('Authorization', `Bearer ${t}`);
  const response = await fetch(url, { ...options, headers });
  if (response.status === 401) {
    const problem = await problemOf(response.clone());
    notify({ type: 'unauthorized', sent, problem, url: String(url) });
  }
  return response;
}

/** An HTTP answer that was not 2xx, with the problem object the service sent. */
export class ProblemError extends Error {
  constructor(status, problem) {
    super(problem?.detail || problem?.title || `HTTP ${status}`);
    this.status = status;
    this.problem = problem ?? { status, title: `HTTP ${status}`, detail: '', errors: [] };
  }
}

async function problemOf(response) {
  const type = response.headers.get('content-type') || '';
  if (type.includes('json')) {
    try { return await response.json(); } catch { /* fall through */ }
  }
  return { status: response.status, title: response.statusText, detail: await response.text(), errors: [] };
}

/** fetch + JSON; throws ProblemError for a non-2xx answer. */
export async function request(url, options = {}) {
  const response = await apiFetch(url, options);
  if (!response.ok) throw new ProblemError(response.status, await problemOf(response));
  if (response.status === 204) return null;
  const type = response.headers.get('content-type') || '';
  return type.includes('json') ? response.json() : response.text();
}

/** GET `url` as a Blob (with the token); throws ProblemError for a non-2xx answer. */
export async function fetchBlob(url, options = {}) {
  const response = await apiFetch(url, options);
  if (!response.ok) throw new ProblemError(response.status, await problemOf(response));
  return response.blob();
}

/** GET `url` as an ArrayBuffer (with the token); throws ProblemError for a non-2xx answer. */
export async function fetchBytes(url, options = {}) {
  const response = await apiFetch(url, options);
  if (!response.ok) throw new ProblemError(response.status, await problemOf(response));
  return response.arrayBuffer();
}

/**
 * Download `url` as file `name` through fetch, so the token goes with it: a Blob behind an object
 * URL, revoked once the browser has taken it.
 */
export async function download(url, name) {
  const blob = await fetchBlob(url);
  const href = URL.createObjectURL(blob);
  const a = document.createElement('a');
  a.href = href;
  a.download = name;
  document.body.append(a);
  a.click();
  a.remove();
  setTimeout(() => URL.revokeObjectURL(href), 60_000);
}

/**
 * Read the Server-Sent Events of `url` with fetch (so the token goes with them) and call
 * `onEvent(type, data)` per event; `onEnd(error?)` once when the stream ends or fails. Returns
 * `{close}`; closing does not call `onEnd`.
 */
export function openEvents(url, onEvent, onEnd = () => {}) {
  const controller = new AbortController();
  let closed = false;
  const finish = (error) => { if (!closed) { closed = true; onEnd(error); } };
  (async () => {
    const response = await apiFetch(url, { headers: { Accept: 'text/event-stream' }, signal: controller.signal, cache: 'no-store' });
    if (!response.ok) throw new ProblemError(response.status, await problemOf(response));
    const reader = response.body.pipeThrough(new TextDecoderStream()).getReader();
    let buffer = '';
    let type = '';
    let data = [];
    for (;;) {
      const { value, done } = await reader.read();
      if (done) break;
      buffer += value;
      const lines = buffer.split(/\r\n|\r|\n/);
      buffer = lines.pop(); // an unfinished line waits for more
      for (const line of lines) {
        if (line === '') { // a blank line ends an event
          if (data.length && !closed) onEvent(type || 'message', data.join('\n'));
          type = '';
          data = [];
          continue;
        }
        if (line.startsWith(':')) continue; // a comment: the keep-alive
        const colon = line.indexOf(':');
        const field = colon < 0 ? line : line.slice(0, colon);
        let v = colon < 0 ? '' : line.slice(colon + 1);
        if (v.startsWith(' ')) v = v.slice(1);
        if (field === 'event') type = v;
        else if (field === 'data') data.push(v);
      }
    }
    finish();
  })().catch((e) => { if (!controller.signal.aborted) finish(e); });
  return {
    close() {
      closed = true;
      controller.abort();
    },
  };
}

/** `el('p', {class: 'x'}, 'text', child)`: an element with attributes and children. */
export function el(tag, attrs = {}, ...children) {
  const node = document.createElement(tag);
  for (const [key, value] of Object.entries(attrs)) {
    if (value === undefined || value === null || value === false) continue;
    if (key.startsWith('on') && typeof value === 'function') node.addEventListener(key.slice(2), value);
    else if (key === 'dataset') Object.assign(node.dataset, value);
    else node.setAttribute(key, value === true ? '' : String(value));
  }
  for (const child of children.flat(Infinity)) {
    if (child === undefined || child === null || child === false) continue;
    node.append(child instanceof Node ? child : String(child));
  }
  return node;
}

export function formatBytes(n) {
  if (n < 1024) return `${n} B`;
  if (n < 1024 * 1024) return `${(n / 1024).toFixed(1)} KiB`;
  return `${(n / 1024 / 1024).toFixed(1)} MiB`;
}

export const FINAL = new Set(['succeeded', 'failed', 'cancelled']);

/** Whether snapshot `next` of a job is older than `known` (answers can arrive out of order). */
export function isStale(known, next) {
  if (!known || known.id !== next.id) return false;
  const rank = (job) => (FINAL.has(job.status) ? 2 : job.status === 'running' ? 1 : 0);
  if (rank(next) !== rank(known)) return rank(next) < rank(known);
  return rank(next) === 1 && next.progress < known.progress;
}

/** A short human label for a job. */
export function jobLabel(job) {
  const name = job.name ? job.name.split(/[.;:(]/)[0].trim() : '';
  return name ? `${job.kind}: ${name}` : `${job.kind} job`;
}
