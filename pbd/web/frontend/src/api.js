// The worker API (pbd/web/API.md): one function per route. Every POST carries a client_event_id
// (a UUID made here, reused when the same request is retried, so the server never appends it
// twice) and the X-CSRF-Token header read from the pbd_csrf cookie.

const RETRIES = 3; // attempts after the first, on network errors and 5xx only
const RETRY_BASE_MS = 300;

/** An error answer of the server: `{"error": {"field", "value", "message"}}` plus the status. */
export class ApiError extends Error {
  constructor(status, body) {
    const err = (body && body.error) || {};
    super(err.message || `the server answered ${status}`);
    this.status = status;
    this.field = err.field ?? null;
    this.value = err.value ?? null;
    this.body = body;
  }
}

let csrfOverride = null;

/** Pages whose server hands the CSRF value in a JSON answer (the editor's session) set it here. */
export function useCsrfToken(value) {
  csrfOverride = value || null;
}

export function csrfToken() {
  if (csrfOverride) return csrfOverride;
  for (const part of document.cookie.split(';')) {
    const [k, ...v] = part.trim().split('=');
    if (k === 'pbd_csrf') return decodeURIComponent(v.join('='));
  }
  return '';
}

/** A random (version 4) UUID; crypto.randomUUID exists only in secure contexts. */
export function uuid() {
  if (globalThis.crypto?.randomUUID) return crypto.randomUUID();
  const b = crypto.getRandomValues(new Uint8Array(16));
  b[6] = (b[6] & 0x0f) | 0x40;
  b[8] = (b[8] & 0x3f) | 0x80;
  const h = [...b].map((x) => x.toString(16).padStart(2, '0')).join('');
  return `${h.slice(0, 8)}-${h.slice(8, 12)}-${h.slice(12, 16)}-${h.slice(16, 20)}-${h.slice(20)}`;
}

const sleep = (ms) => new Promise((r) => setTimeout(r, ms));

/** One JSON request with retries on network errors and 5xx (the same body, so the same ids). */
export async function request(method, path, body) {
  const init = { method, credentials: 'same-origin', headers: { Accept: 'application/json' } };
  if (body !== undefined) {
    init.headers['Content-Type'] = 'application/json';
    init.headers['X-CSRF-Token'] = csrfToken();
    init.body = JSON.stringify(body); // the same bytes, with the same client_event_id, on retry
  }
  let lastError = null;
  for (let attempt = 0; attempt <= RETRIES; attempt++) {
    if (attempt > 0) await sleep(RETRY_BASE_MS * 2 ** (attempt - 1));
    let res;
    try {
      res = await fetch(path, init);
    } catch (e) {
      lastError = e; // network: the request may or may not have arrived; retry with the same id
      continue;
    }
    let data = null;
    try {
      data = await res.json();
    } catch {
      data = null;
    }
    if (res.ok) return data;
    lastError = new ApiError(res.status, data);
    if (res.status < 500) throw lastError; // 4xx: retrying cannot help
  }
  throw lastError instanceof ApiError ? lastError : new ApiError(0, { error: { message: `network: ${lastError}` } });
}

export const post = (path, fields = {}) => request('POST', path, { client_event_id: uuid(), ...fields });
const task = (id) => `/api/w/tasks/${encodeURIComponent(id)}`;

export const getSession = () => request('GET', '/api/w/session');
export const getInstructions = () => request('GET', '/api/w/instructions');
export const markInstructionsViewed = () => post('/api/w/instructions/viewed');
export const getTask = (taskId) => request('GET', task(taskId));
/** pose_base: [x, y, z, qx, qy, qz, qw] in base_link [m]; final: false mid-drag, true at its end. */
export const postEdit = (taskId, { expectedVersion, stepId, poseBase, workerClockMs, final, gestureId }) =>
  post(`${task(taskId)}/edits`, {
    expected_version: expectedVersion,
    step_id: stepId,
    pose_base: poseBase,
    worker_clock_ms: workerClockMs, // Date.now() of the worker's browser [ms]
    final,
    ...(gestureId ? { gesture_id: gestureId } : {}), // the drag this edit belongs to
  });
export const undo = (taskId, expectedVersion) => post(`${task(taskId)}/undo`, { expected_version: expectedVersion });
export const redo = (taskId, expectedVersion) => post(`${task(taskId)}/redo`, { expected_version: expectedVersion });
export const submitTask = (taskId, confidence) => post(`${task(taskId)}/submit`, { confidence });
export const skipTask = (taskId, reason = 'cannot be fixed') => post(`${task(taskId)}/skip`, { reason });
export const getQuestionnaire = () => request('GET', '/api/w/questionnaire');
export const postQuestionnaire = (answers) => post('/api/w/questionnaire', { answers });
