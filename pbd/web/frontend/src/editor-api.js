// The editor's routes (the contract: pbd/web/API.md, section "PbD+A editor"): the local user's
// session, the catalog, opening a demonstration (which starts
// an adaptation), one POST per operation, execution. Requests go through api.js (retries with
// the same client_event_id, so a retry never appends twice).

import { post, request, useCsrfToken } from './api.js';

/** {user, csrf}; the CSRF value goes on every POST from now on. */
export async function getSession() {
  const s = await request('GET', '/api/e/session');
  useCsrfToken(s.csrf);
  return s;
}

export const getCatalog = () => request('GET', '/api/e/catalog');
export const getDemonstration = (demoId) => request('GET', `/api/e/demonstration?demo_id=${encodeURIComponent(demoId)}`);

/**
 * {sourceDemoId|null, sceneId?, observed?, demoId?, actionId?, robot?, provider?} -> EDITOR of the
 * new adaptation. `observed`: [{landmark_id, dims, pose_base}] of a NEW scene named `sceneId`
 * (its objects are matched to the source's landmarks live: 422 names the unmatched one).
 */
export const openDemonstration = ({ sourceDemoId, sceneId, observed, demoId, actionId, robot, provider }) =>
  post('/api/e/open', {
    source_demo_id: sourceDemoId ?? null,
    ...(sceneId ? { scene_id: sceneId } : {}),
    ...(observed ? { observed } : {}),
    ...(demoId ? { demo_id: demoId } : {}),
    ...(actionId ? { action_id: actionId } : {}),
    ...(robot ? { robot } : {}),
    ...(provider ? { provider } : {}),
  });

/** One operation (one gesture): `fields` as the ops table (step_ids, order, frame, pose_base, ...). */
export const operate = (editor, op, fields = {}) =>
  post('/api/e/ops', {
    demo_id: editor.demo_id,
    expected_version: editor.version,
    op,
    worker_clock_ms: Date.now(), // the page's clock, epoch [ms]: Table I's seconds from real use
    ...fields,
  });

export const execute = (editor) => post('/api/e/execute', { demo_id: editor.demo_id });
