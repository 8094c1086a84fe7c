// Talking to the service: JSON requests whose errors arrive as RFC 9457 problems, and small
// DOM helpers shared by the page's modules.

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
  const response = await fetch(url, options);
  if (!response.ok) throw new ProblemError(response.status, await problemOf(response));
  if (response.status === 204) return null;
  const type = response.headers.get('content-type') || '';
  return type.includes('json') ? response.json() : response.text();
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
