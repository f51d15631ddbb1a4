// The PbD+A editor (the adaptation paper's GUI, Fig. 2 and 5b) as a page of the web app: the 3D
// view of the crowd task (scene.js: table, landmarks, robot from its URDF; markers.js: gripper
// markers, lines, the 6-DoF gizmo) beside the list view (editor-list.js). Every operation is
// one gesture and one request (POST /api/e/ops), answered with the whole demonstration as the
// server now sees it (poses re-resolved, reachability of every step), which the page then
// draws; nothing is edited locally except the marker being dragged. Undo and redo are
// operations too (new events on the server, never deletions).

import * as THREE from 'three';
import * as api from './editor-api.js';
import { StepList, frameText } from './editor-list.js';
import { ContextMenu } from './editor-menu.js';
import { ObservedScene } from './editor-scene.js';
import { Markers, gripperMeshes } from './markers.js';
import { h, renderUnreachable, replace } from './panels.js';
import { View, poseParts } from './scene.js';
import { gripperOf } from './style.js';

const $ = (id) => document.getElementById(id);
const HAND_BLUE = 0x2f7dff;
const HAND_OPACITY = 0.55;
const MOVE_EPS_M = 1e-5; // a gizmo release closer than this to its start moved nothing
const TURN_EPS_RAD = 1e-5;
// The hand's default orientation: a top-down grasp (the end-effector's x axis, its approach,
// points down; robots/pbda.py's TOP_DOWN_QUATERNION).
const TOP_DOWN = new THREE.Quaternion().setFromRotationMatrix(new THREE.Matrix4().set(0, 1, 0, 0, 0, 0, -1, 0, -1, 0, 0, 0, 0, 0, 0, 1));

function showPage(name) {
  for (const p of ['open', 'editor']) $(`page-${p}`).hidden = p !== name;
  document.body.dataset.phase = name;
}

function fatal(message) {
  const box = $('fatal');
  box.textContent = message;
  box.hidden = false;
  document.body.dataset.phase = 'error';
}

const poseMatrix = (pose) => {
  const [p, q] = poseParts(pose);
  return new THREE.Matrix4().compose(p, q, new THREE.Vector3(1, 1, 1));
};
const matrixPose = (m) => {
  const p = new THREE.Vector3();
  const q = new THREE.Quaternion();
  m.decompose(p, q, new THREE.Vector3());
  return [p.x, p.y, p.z, q.x, q.y, q.z, q.w];
};
const cm = (m) => `${(m * 100).toFixed(1)} cm`;

/** What a refused operation says: the step it names, the field and value otherwise. */
export function refusal(err) {
  const f = err.field ?? '';
  if (f.startsWith('step_id')) return `Refused: step ${err.value} is no longer in this demonstration (deleted in another tab?). The list is reloaded.`;
  if (err.status === 409 && f === 'expected_version') return 'This demonstration was changed elsewhere (another tab?): the list is reloaded to its current state.';
  if (err.status === 409 && (f === 'undo' || f === 'redo')) return `Nothing to ${f}.`;
  if (err.status === 422 && f.startsWith('landmarks.')) return `Refused: the demonstration\u2019s ${err.value} matches no object of the new scene. ${err.message}`;
  const what = f ? ` (${f}${err.value !== null && err.value !== undefined ? ` = ${JSON.stringify(err.value)}` : ''})` : '';
  return `Refused: ${err.message}${what}`;
}

class Editor {
  constructor() {
    this.doc = null; // EDITOR (the contract): the demonstration as last answered
    this.busy = false;
    this.view = new View($('view'));
    this.markers = new Markers(this.view, {
      onSelect: () => {},
      onPick: (id, e) => this.list.pick(id, e),
      onDragStart: (id) => this.dragStart(id),
      onDragMove: (id, pose) => this.dragMove(id, pose),
      onDragEnd: (id, pose) => this.dragEnd(id, pose),
      onContextMenu: (id, e) => this.openMenu(id, { x: e.clientX, y: e.clientY }),
    });
    this.list = new StepList($('steps'), {
      onSelection: (ids, primary) => this.selectionChanged(ids, primary),
      onReorder: (arm, order) => this.run('reorder', { arm, order }, 'Reordered.'),
      onActivate: () => this.markers.focusSelected(),
      onContextMenu: (id, at) => this.openMenu(id, at),
    });
    this.menu = new ContextMenu();
    this.hand = null;
    this.handGripper = 'closed';
    this.drag = null;
    this.wire();
  }

  // ---------------------------------------------------------------- wiring

  wire() {
    $('op-duplicate').addEventListener('click', () => this.duplicate());
    $('op-delete').addEventListener('click', () => this.remove());
    $('op-group').addEventListener('click', () => this.group());
    $('op-frame').addEventListener('click', () => this.changeFrame());
    $('op-record').addEventListener('click', () => this.record());
    $('hand-to-step').addEventListener('click', () => this.handToSelected());
    $('undo').addEventListener('click', () => this.undoRedo('undo'));
    $('redo').addEventListener('click', () => this.undoRedo('redo'));
    $('execute').addEventListener('click', () => this.execute());
    $('focus').addEventListener('click', () => this.markers.focusSelected());
    $('reset-view').addEventListener('click', () => this.view.resetCamera());
    for (const id of ['hand-x', 'hand-y', 'hand-z']) {
      $(id).addEventListener('input', () => this.handFromFields({ quiet: true })); // follows the typing
      $(id).addEventListener('change', () => this.handFromFields());
    }
    for (const el of document.querySelectorAll('input[name="hand-gripper"]')) {
      el.addEventListener('change', () => {
        this.handGripper = el.value;
        this.buildHand();
      });
    }
    for (const c of [this.markers.translate, this.markers.rotate]) c.addEventListener('objectChange', () => c.object === this.hand && this.handToFields());
    $('snap-move').addEventListener('change', () => this.applySnap());
    $('snap-turn').addEventListener('change', () => this.applySnap());
    document.addEventListener('keydown', (e) => this.key(e));
    this.applySnap();
  }

  applySnap() {
    const move = Number($('snap-move').value);
    const turn = Number($('snap-turn').value);
    this.markers.offsetSnap = move > 0 ? move : null;
    this.markers.rotate.setRotationSnap(turn > 0 ? THREE.MathUtils.degToRad(turn) : null);
  }

  key(e) {
    if (document.body.dataset.phase !== 'editor') return;
    const inField = e.target.closest?.('input, textarea, select');
    const mod = e.ctrlKey || e.metaKey;
    const k = e.key.toLowerCase();
    if (mod && !e.altKey && k === 'z' && !inField) {
      e.preventDefault();
      this.undoRedo(e.shiftKey ? 'redo' : 'undo');
    } else if (mod && k === 'y' && !inField) {
      e.preventDefault();
      this.undoRedo('redo');
    } else if (inField) {
      // typing in a field: no single-key shortcuts
    } else if (mod && k === 'd') {
      e.preventDefault();
      this.duplicate();
    } else if (mod && k === 'a') {
      e.preventDefault();
      this.list.selectAll();
    } else if (mod || e.altKey) {
      // other modified keys: the browser's (and the list's alt+arrows)
    } else if (e.key === 'Delete' || e.key === 'Backspace') {
      e.preventDefault();
      this.remove();
    } else if (k === 'g') {
      this.group();
    } else if (k === 'r') {
      this.record();
    } else if (k === 'h') {
      this.handToSelected();
    } else if (k === 'f') {
      this.markers.focusSelected();
    } else if (k === 'e') {
      this.execute();
    } else if (e.key === 'Escape') {
      this.list.setSelection([]);
    }
  }

  // ---------------------------------------------------------------- opening

  async start() {
    try {
      this.session = await api.getSession();
    } catch (err) {
      if (err.status === 401) {
        window.location.assign('/e/login');
        return;
      }
      fatal(`The editor could not start: ${err.message}`);
      return;
    }
    const params = new URLSearchParams(window.location.search);
    const demoId = params.get('demo');
    if (demoId) {
      try {
        await this.show(await api.getDemonstration(demoId));
        return;
      } catch (err) {
        this.pickerMessage = `Could not open ${demoId}: ${err.message}`;
      }
    }
    await this.picker();
  }

  /** The open page: the demonstration to start from (or none), the scene, the new one's name. */
  async picker() {
    showPage('open');
    const catalog = await api.getCatalog();
    this.catalog = catalog;
    const demos = catalog.demonstrations ?? [];
    const scenes = catalog.scenes ?? [];
    const source = h('select', { id: 'open-source', name: 'source' },
      h('option', { value: '' }, 'nothing: record a new demonstration from scratch'),
      demos.map((d) => h('option', { value: d.demo_id, dataset: { robot: d.robot, scene: d.scene_id ?? '' } }, `${d.demo_id} (${d.steps} steps, ${d.robot}${d.provider ? `, ${d.provider}` : ''})`)),
    );
    const scene = h('select', { id: 'open-scene', name: 'scene' },
      h('option', { value: '' }, 'the scene it was recorded in'),
      scenes.map((s) => h('option', { value: s.scene_id, dataset: { robot: s.robot } }, `${s.scene_id} (${s.robot}, ${s.landmarks?.length ?? 0} objects${s.has_goal ? ', can execute' : ''})`)),
    );
    const name = h('input', { id: 'open-demo-id', name: 'demo_id', type: 'text', placeholder: 'optional, e.g. s1/target/pbda/alice/t1', size: 40 });
    const action = h('input', { id: 'open-action-id', name: 'action_id', type: 'text', placeholder: 'needed from scratch, e.g. pbda/s1/target', size: 40 });
    const robot = h('select', { id: 'open-robot', name: 'robot' }, h('option', { value: '' }, 'as the source demonstration (or the scene)'), h('option', { value: 'fetch' }, 'Fetch'), h('option', { value: 'pr2' }, 'PR2'));
    const how = h('select', { id: 'open-provider', name: 'provider' },
      h('option', { value: '' }, 'adapt it (PbD+A), or demonstrate from scratch'),
      h('option', { value: 'adaptation' }, 'adapt it (PbD+A: edit its steps)'),
      h('option', { value: 'local_user' }, 'demonstrate (baseline: record more steps)'));
    const status = h('p', { class: 'status', id: 'open-status', role: 'status' }, this.pickerMessage ?? '');
    const button = h('button', { type: 'submit', class: 'primary', id: 'open-submit' }, 'Open in the editor');
    const field = (label, input, hint) => h('p', {}, h('label', {}, h('span', { class: 'q-label' }, label), input), hint ? h('span', { class: 'hint' }, hint) : null);
    const observed = new ObservedScene();
    const sceneOf = (id) => scenes.find((s) => s.scene_id === id) ?? null;
    const baseScene = () => sceneOf(scene.value) ?? sceneOf(source.selectedOptions[0]?.dataset.scene ?? '');
    observed.startFrom(baseScene());
    for (const el of [scene, source]) el.addEventListener('change', () => observed.startFrom(baseScene()));
    const form = h('form', { class: 'open-form', novalidate: true },
      field('Start from', source),
      field('Scene', scene, 'A scene where the objects are placed differently: the demonstration\u2019s objects are matched to it by their size.'),
      observed.el,
      field('Name of the new demonstration', name),
      field('Action (goal)', action),
      field('Robot', robot),
      field('How', how, 'Recorded for the programming-effort table (Table I): both ways may use every operation.'),
      button, status);
    form.addEventListener('submit', async (e) => {
      e.preventDefault();
      status.classList.remove('error');
      let live = null;
      try {
        live = observed.on ? observed.value() : null;
      } catch (err) {
        status.textContent = err.message;
        status.classList.add('error');
        return;
      }
      button.disabled = true;
      status.textContent = 'Opening\u2026';
      observed.mark(null);
      try {
        const doc = await api.openDemonstration({
          sourceDemoId: source.value || null,
          sceneId: live ? live.sceneId : scene.value || null,
          observed: live ? live.observed : null,
          demoId: name.value.trim() || null,
          actionId: action.value.trim() || null,
          robot: robot.value || (source.value ? null : scene.selectedOptions[0]?.dataset.robot) || null,
          provider: how.value || null,
        });
        const url = new URL(window.location.href);
        url.searchParams.set('demo', doc.demo_id);
        window.history.replaceState(null, '', url);
        await this.show(doc);
      } catch (err) {
        status.textContent = refusal(err);
        status.classList.add('error');
        button.disabled = false;
        // an unmatched landmark (422): mark the object it came closest to
        const closest = (err.body?.matching ?? []).find((m) => !m.matched_to)?.closest;
        if (live && closest) observed.mark(closest);
      }
    });
    replace($('demo-picker'), form);
  }

  // ---------------------------------------------------------------- drawing the answer

  async show(doc) {
    showPage('editor');
    const first = !this.doc || this.doc.demo_id !== doc.demo_id;
    if (first) {
      await this.view.setScene(doc.scene);
      this.gripper = gripperOf(doc.scene?.robot ?? doc.robot);
    }
    this.apply(doc, { rebuild: true });
    if (first) {
      this.buildHand();
      this.placeHandDefault();
      this.homeCamera();
      this.view.resetCamera();
      this.setStatus('Select steps in the list or the view, then use an operation. Every operation is saved at once.');
    }
  }

  /** Draws EDITOR `doc`: markers, rows, counts, buttons; keeps the selection where it can. */
  apply(doc, { rebuild = false } = {}) {
    if (this.menu?.isOpen) this.menu.close({ restoreFocus: false }); // its choices were for the old state
    const before = this.doc;
    this.doc = doc;
    const task = { scene: doc.scene, demo: { steps: doc.steps }, reachability: doc.steps };
    const sameSteps = before && before.steps.map((s) => s.step_id).join() === doc.steps.map((s) => s.step_id).join();
    if (rebuild || !sameSteps) this.markers.setTask(task);
    else this.markers.update(task);
    const rows = doc.steps.map((s) => ({ step: s, reachable: s.reachable, reason: s.reason, colour: this.markers.byId.get(s.step_id)?.ramp }));
    this.list.setRows(rows);
    this.selectionChanged(this.list.selected, this.list.primary, { silent: true });
    $('demo-title').textContent = doc.demo_id;
    const matched = (doc.matching ?? []).filter((m) => m.matched_to && m.matched_to !== m.landmark_id);
    $('demo-meta').textContent = [
      `action ${doc.action_id}`,
      `robot ${doc.robot}`,
      `scene ${doc.scene_id ?? 'as recorded'}`,
      doc.parent_demo_id ? `adapted from ${doc.parent_demo_id}` : 'recorded from scratch',
      matched.length ? `objects matched: ${matched.map((m) => `${m.landmark_id} \u2192 ${m.matched_to} (L1 ${Number(m.l1_m).toFixed(3)} m)`).join(', ')}` : null,
      `version ${doc.version}`,
      doc.effort ? `${doc.effort.demo_gestures} DEMO, ${doc.effort.mod_gestures} MOD gestures` : null,
    ].filter(Boolean).join(' \u00b7 ');
    renderUnreachable($('unreachable'), doc.unreachable ?? doc.steps.filter((s) => !s.reachable).length);
    this.frameOptions();
    this.renderExecution(doc.last_execution);
    this.refreshButtons();
  }

  frameOptions() {
    const sel = $('frame-select');
    const was = sel.value;
    const lms = this.doc.scene?.landmarks ?? [];
    replace(sel,
      h('option', { value: 'previous' }, 'the previous step'),
      h('option', { value: 'base' }, 'the robot base'),
      lms.map((lm) => h('option', { value: `landmark:${lm.landmark_id}` }, `landmark ${lm.label ?? lm.landmark_id}`)),
    );
    if ([...sel.options].some((o) => o.value === was)) sel.value = was;
  }

  refreshButtons() {
    const ids = this.list.selected;
    const none = !this.doc || this.busy;
    $('op-duplicate').disabled = none || !ids.length;
    $('op-delete').disabled = none || !ids.length;
    $('op-group').disabled = none || ids.length < 2;
    $('op-frame').disabled = none || !ids.length;
    $('hand-to-step').disabled = none || !ids.length;
    $('op-record').disabled = none;
    $('undo').disabled = none || !this.doc.can_undo;
    $('redo').disabled = none || !this.doc.can_redo;
    $('execute').disabled = none || !this.doc.steps.length;
  }

  selectionChanged(ids, primary, { silent = false } = {}) {
    if (primary) {
      this.markers.select(primary);
    } else {
      this.markers.select(null);
      if (this.hand) this.markers.attachGizmo(this.hand);
    }
    this.markers.setMarked(ids);
    const byId = new Map((this.doc?.steps ?? []).map((s) => [s.step_id, s]));
    const sel = $('selection');
    if (!ids.length) sel.textContent = 'No step selected: the arrows and rings move the robot\u2019s hand.';
    else if (ids.length === 1) {
      const s = byId.get(ids[0]);
      const where = frameText(s, (sid) => this.list.numberOf(sid));
      sel.textContent = `Step ${this.list.numberOf(ids[0])} selected (frame ${where}, gripper ${s.gripper}, ${s.reachable ? 'reachable' : `unreachable: ${s.reason?.text ?? ''}`}). Drag its arrows to move it, its rings to turn it.`;
    } else {
      const nums = ids.map((id) => this.list.numberOf(id)).join(', ');
      sel.textContent = `${ids.length} steps selected (${nums}). The gizmo on step ${this.list.numberOf(primary)} moves them together.`;
    }
    if (!silent) this.refreshButtons();
  }

  homeCamera() {
    const pts = [];
    for (const lm of this.doc.scene?.landmarks ?? []) pts.push(new THREE.Vector3(...lm.pose_base.slice(0, 3)));
    for (const s of this.doc.steps) pts.push(new THREE.Vector3(...s.pose_base.slice(0, 3)));
    if (!pts.length) return this.view.setHome(null, null);
    const box = new THREE.Box3().setFromPoints(pts);
    const c = box.getCenter(new THREE.Vector3());
    const size = Math.max(box.getSize(new THREE.Vector3()).length(), 0.5);
    const d = 0.75 * size + 0.35;
    // from behind the robot's right shoulder and above, looking at the objects and the steps
    this.view.setHome([c.x - 0.75 * d, c.y - 0.75 * d, c.z + 0.8 * d], [c.x, c.y, c.z]);
  }

  // ---------------------------------------------------------------- the right-click menu (Fig. 2a)

  /**
   * The menu of step `id` (right-clicked on its marker or row): its frame (the robot base, each
   * landmark of the scene, the previous step; the current one marked with an x), group,
   * duplicate, delete. It acts on the selection when `id` is in it, else on `id` alone (selected
   * first, as a click would). The focus goes back to the list when it closes.
   */
  openMenu(id, at) {
    if (!this.doc || this.busy || document.body.dataset.phase !== 'editor') return;
    if (!this.list.selected.includes(id)) this.list.pick(id, {});
    const ids = this.selectedInOrder();
    const byId = new Map(this.doc.steps.map((s) => [s.step_id, s]));
    const steps = ids.map((x) => byId.get(x)).filter(Boolean);
    if (!steps.length) return;
    const all = (pred) => steps.every((s) => pred(s.frame ?? { kind: 'base' }));
    const nums = ids.map((x) => this.list.numberOf(x));
    const what = ids.length === 1 ? `step ${nums[0]}` : `steps ${nums.join(', ')}`;
    const frame = (f, label) => () => this.changeFrame(f, label);
    const firsts = steps.filter((s) => s.index === 0).map((s) => this.list.numberOf(s.step_id));
    const lms = this.doc.scene?.landmarks ?? [];
    this.menu.open({
      x: at.x,
      y: at.y,
      label: `operations on ${what}`,
      onClose: () => this.list.focus(),
      items: [
        { heading: `Frame of ${what}` },
        { id: 'menu-frame-base', label: 'Robot base', checked: all((f) => f.kind === 'base'), onSelect: frame({ kind: 'base' }, 'the robot base') },
        ...lms.map((lm) => ({
          id: `menu-frame-landmark-${lm.landmark_id}`,
          label: `Landmark ${lm.label ?? lm.landmark_id}`,
          checked: all((f) => f.kind === 'landmark' && f.landmark_id === lm.landmark_id),
          onSelect: frame({ kind: 'landmark', landmark_id: lm.landmark_id }, `landmark ${lm.label ?? lm.landmark_id}`),
        })),
        {
          id: 'menu-frame-previous',
          label: 'Previous step',
          checked: all((f) => f.kind === 'previous'),
          disabled: firsts.length > 0,
          hint: firsts.length ? `step ${firsts.join(', ')} is the first of its arm: no previous step` : undefined,
          onSelect: frame({ kind: 'previous' }, 'the previous step'),
        },
        { separator: true },
        { id: 'menu-group', label: 'Group (G)', disabled: ids.length < 2, hint: ids.length < 2 ? 'select two or more consecutive steps' : undefined, onSelect: () => this.group() },
        { id: 'menu-duplicate', label: 'Duplicate (Ctrl+D)', onSelect: () => this.duplicate() },
        { id: 'menu-delete', label: 'Delete (Delete)', onSelect: () => this.remove() },
      ],
    });
  }

  // ---------------------------------------------------------------- the hand (recording)

  buildHand() {
    const keep = this.hand ? [this.hand.position.clone(), this.hand.quaternion.clone()] : null;
    const attached = this.hand && this.markers.translate.object === this.hand;
    if (this.hand) {
      this.hand.traverse((o) => o.geometry?.dispose());
      this.hand.removeFromParent();
    }
    const material = new THREE.MeshStandardMaterial({ color: HAND_BLUE, transparent: true, opacity: HAND_OPACITY, roughness: 0.4, depthWrite: false });
    this.hand = new THREE.Group();
    this.hand.name = 'hand';
    for (const m of gripperMeshes(this.gripper ?? gripperOf('fetch'), this.handGripper === 'open', material)) {
      m.raycast = () => {}; // the gizmo handles it; clicks go through to the markers
      this.hand.add(m);
    }
    if (keep) {
      this.hand.position.copy(keep[0]);
      this.hand.quaternion.copy(keep[1]);
    }
    this.view.scene.add(this.hand);
    if (attached || !this.list.selected.length) this.markers.attachGizmo(this.hand);
    this.view.requestRender();
  }

  /** The hand starts over the last step (or the first object) in a top-down grasp. */
  placeHandDefault() {
    const last = this.doc.steps.at(-1);
    if (last) {
      this.setHandPose(last.pose_base);
    } else {
      const lm = this.doc.scene?.landmarks?.[0];
      const p = lm ? new THREE.Vector3(lm.pose_base[0], lm.pose_base[1], lm.pose_base[2] + 0.15) : new THREE.Vector3(0.7, 0, 0.9);
      this.hand.position.copy(p);
      this.hand.quaternion.copy(TOP_DOWN);
    }
    this.handToFields();
  }

  /** The hand's group is its tool frame (as a marker's); `pose` is the end-effector's. */
  setHandPose(pose) {
    const [p, q] = poseParts(pose);
    this.hand.quaternion.copy(q);
    this.hand.position.copy(p).add(new THREE.Vector3(this.gripper.toolOffset, 0, 0).applyQuaternion(q));
    this.handToFields();
    this.view.requestRender();
  }

  handPose() {
    const g = this.hand;
    const p = g.position.clone().sub(new THREE.Vector3(this.gripper.toolOffset, 0, 0).applyQuaternion(g.quaternion));
    const q = g.quaternion.clone().normalize();
    return [p.x, p.y, p.z, q.x, q.y, q.z, q.w];
  }

  handToFields() {
    if (!this.hand) return;
    const p = this.hand.position;
    $('hand-x').value = p.x.toFixed(3);
    $('hand-y').value = p.y.toFixed(3);
    $('hand-z').value = p.z.toFixed(3);
  }

  handFromFields({ quiet = false } = {}) {
    const raw = ['hand-x', 'hand-y', 'hand-z'].map((id) => $(id).value.trim());
    const v = raw.map(Number);
    if (raw.some((x) => x === '') || v.some((x) => !Number.isFinite(x))) {
      if (!quiet) this.setStatus('The hand\u2019s x, y and z must be numbers (metres).', true);
      return;
    }
    this.hand.position.set(...v);
    this.view.requestRender();
  }

  handToSelected() {
    const id = this.list.primary;
    const s = id && this.doc.steps.find((x) => x.step_id === id);
    if (!s) return;
    this.setHandPose(s.pose_base);
    this.setStatus(`The hand is at step ${this.list.numberOf(id)}'s pose. Press Escape to move it with the arrows.`);
  }

  // ---------------------------------------------------------------- dragging steps with the gizmo

  /** Steps that hang off `ids` through step frames (they move with them, as on the server). */
  dependants(ids) {
    const moved = new Set(ids);
    let grew = true;
    while (grew) {
      grew = false;
      for (const s of this.doc.steps) {
        const f = s.frame;
        if (!moved.has(s.step_id) && (f?.kind === 'previous' || f?.kind === 'step') && moved.has(f.step_id)) {
          moved.add(s.step_id);
          grew = true;
        }
      }
    }
    for (const id of ids) moved.delete(id);
    return moved;
  }

  dragStart(id) {
    const byId = new Map(this.doc.steps.map((s) => [s.step_id, s]));
    const others = this.list.selected.filter((x) => x !== id);
    const followers = new Set([...others, ...this.dependants([id, ...others])]);
    this.drag = {
      id,
      start: this.markers.eePose(id),
      followers: [...followers].map((f) => [f, byId.get(f).pose_base]),
    };
  }

  dragMove(id, pose) {
    const d = this.drag;
    if (!d || d.id !== id) return;
    const motion = poseMatrix(pose).multiply(poseMatrix(d.start).invert());
    for (const [f, p] of d.followers) this.markers.setStepPose(f, matrixPose(motion.clone().multiply(poseMatrix(p))));
    const dp = pose.slice(0, 3).map((v, k) => v - d.start[k]);
    const turn = this.turnAngle(d.start, pose);
    $('drag-readout').textContent = `moving by x ${cm(dp[0])}, y ${cm(dp[1])}, z ${cm(dp[2])}${turn > TURN_EPS_RAD ? `, turned ${THREE.MathUtils.radToDeg(turn).toFixed(0)}\u00b0` : ''}`;
  }

  turnAngle(a, b) {
    const qa = new THREE.Quaternion(a[3], a[4], a[5], a[6]);
    const qb = new THREE.Quaternion(b[3], b[4], b[5], b[6]);
    return qa.angleTo(qb);
  }

  async dragEnd(id, pose) {
    const d = this.drag;
    this.drag = null;
    if (!d || d.id !== id) return;
    const dist = Math.hypot(...pose.slice(0, 3).map((v, k) => v - d.start[k]));
    if (dist < MOVE_EPS_M && this.turnAngle(d.start, pose) < TURN_EPS_RAD) {
      this.apply(this.doc); // a press on the gizmo that moved nothing
      return;
    }
    const ids = [id, ...this.list.selected.filter((x) => x !== id)];
    const n = ids.length;
    const what = n === 1 ? `step ${this.list.numberOf(id)}` : `${n} steps`;
    await this.run('move', { step_ids: ids, pose_base: pose }, `Moved ${what} (${$('drag-readout').textContent.replace('moving by ', 'by ')}).`);
    $('drag-readout').textContent = '';
  }

  // ---------------------------------------------------------------- operations

  /** One operation: one request, one gesture; the answer is drawn; refusals are said. */
  async run(op, fields, done) {
    if (!this.doc || this.busy) return null;
    this.busy = true;
    this.refreshButtons();
    this.setStatus('Saving\u2026');
    try {
      const doc = await api.operate(this.doc, op, fields);
      this.apply(doc);
      this.setStatus(typeof done === 'function' ? done(doc) : done);
      return doc;
    } catch (err) {
      this.refused(err);
      return null;
    } finally {
      this.busy = false;
      this.refreshButtons();
    }
  }

  refused(err) {
    const doc = err.body?.demonstration;
    if (doc) this.apply(doc, { rebuild: true }); // a conflict: the server's current state
    else if (this.doc) this.apply(this.doc, { rebuild: true }); // put a dragged marker back
    this.setStatus(refusal(err), true);
  }

  selectedInOrder() {
    const sel = new Set(this.list.selected);
    return this.list.ids().filter((id) => sel.has(id));
  }

  async duplicate() {
    const ids = this.selectedInOrder();
    if (!ids.length) return this.setStatus('Select the steps to duplicate first (click a row, Shift+click a range).');
    if ($('op-duplicate').disabled) return;
    const doc = await this.run('duplicate', { step_ids: ids }, (d) => `Copied ${ids.length} step${ids.length === 1 ? '' : 's'} to the end of the list.`);
    const made = doc?.op?.created_step_ids;
    if (made?.length) this.list.setSelection(made);
  }

  async remove() {
    const ids = this.selectedInOrder();
    if (!ids.length) return this.setStatus('Select the steps to delete first.');
    if ($('op-delete').disabled) return;
    const nums = ids.map((id) => this.list.numberOf(id)).join(', ');
    const doc = await this.run('delete', { step_ids: ids }, `Deleted step${ids.length === 1 ? '' : 's'} ${nums}; steps relative to them kept their place.`);
    if (doc) this.list.setSelection([]);
  }

  async group() {
    const ids = this.selectedInOrder();
    if (ids.length < 2) return this.setStatus('Select two or more consecutive steps to group (Shift+click the last).');
    if ($('op-group').disabled) return;
    const first = this.list.numberOf(ids[0]);
    await this.run('group', { step_ids: ids }, `Grouped steps ${ids.map((id) => this.list.numberOf(id)).join(', ')}: each is relative to the one before it, so moving step ${first} moves them all.`);
  }

  async changeFrame(frame = null, label = null) {
    const ids = this.selectedInOrder();
    if (!ids.length) return this.setStatus('Select the steps whose frame to change first.');
    if ($('op-frame').disabled) return;
    if (!frame) {
      const v = $('frame-select').value;
      frame = v.startsWith('landmark:') ? { kind: 'landmark', landmark_id: v.slice('landmark:'.length) } : { kind: v };
      label = $('frame-select').selectedOptions[0]?.textContent ?? v;
    }
    // one request for one step or several: one gesture, one append on the server (all or nothing)
    const nums = ids.map((x) => this.list.numberOf(x)).join(', ');
    const done = ids.length === 1 ? `Step ${nums} is now relative to ${label}.` : `Steps ${nums} are now relative to ${label}.`;
    await this.run('change_frame', { step_ids: ids, frame }, done);
  }

  async record() {
    if ($('op-record').disabled) return;
    const arm = this.doc.steps.find((s) => s.step_id === this.list.primary)?.arm;
    const doc = await this.run('record', { pose_base: this.handPose(), gripper: this.handGripper, ...(arm ? { arm } : {}) }, (d) => {
      const s = d.steps.find((x) => x.step_id === d.op?.created_step_ids?.[0]);
      return s ? `Recorded step ${this.list.numberOf(s.step_id)} (gripper ${s.gripper}, frame ${frameText(s, (sid) => this.list.numberOf(sid))}).` : 'Recorded a step.';
    });
    if (doc) this.list.setSelection([]);
  }

  async undoRedo(which) {
    if (!this.doc || $(which).disabled) return;
    await this.run(which, {}, which === 'undo' ? 'Undone.' : 'Redone.');
  }

  async execute() {
    if (!this.doc || $('execute').disabled) return;
    this.busy = true;
    this.refreshButtons();
    this.setStatus('Executing on the simulated robot\u2026');
    try {
      const { execution, demonstration } = await api.execute(this.doc);
      this.apply(demonstration);
      this.renderExecution(execution);
      this.setStatus(execution.success ? 'The simulated execution succeeded.' : `The simulated execution failed: ${execution.failure_reason ?? execution.outcome}.`, !execution.success);
    } catch (err) {
      this.setStatus(refusal(err), true);
    } finally {
      this.busy = false;
      this.refreshButtons();
    }
  }

  renderExecution(ex) {
    const box = $('execution');
    if (!ex) {
      replace(box);
      return;
    }
    const ok = Boolean(ex.success);
    const rec = ex.recording;
    replace(box, h('div', { class: `result ${ok ? 'succeeded' : 'failed'}`, id: 'execution-result', dataset: { outcome: ex.outcome, success: String(ok) } },
      h('span', { class: 'label' }, `simulated execution ${ex.execution_id ?? ''}`),
      h('p', { class: 'outcome' }, h('strong', {}, ok ? 'Succeeded' : `Failed (${ex.outcome})`), ex.failure_reason ? `: ${ex.failure_reason.replace(/_/g, ' ')}` : ''),
      ex.detail ? h('p', { class: 'detail' }, ex.detail) : null,
      rec?.url ? h('p', {}, h('a', { href: rec.url, id: 'recording-link', download: '' }, 'Open the rerun recording (.rrd)'), rec.open ? h('span', { class: 'hint' }, ` or run: ${rec.open}`) : null) : null,
    ));
  }

  setStatus(text, error = false) {
    const el = $('status');
    el.textContent = text;
    el.classList.toggle('error', error);
  }
}

const editor = new Editor();

/** Test hooks for the browser tests (read-only views of the page's state, plus projections). */
window.__pbdEditor = {
  editor,
  doc: () => editor.doc,
  ready: () => Boolean(editor.doc && editor.view.ready),
  idle: () => !editor.busy,
  selected: () => [...editor.list.selected],
  gizmoHandleScreen: (axis, mode = 'translate', delta = 0) => editor.markers.gizmoHandleScreen(axis, mode, delta),
  stepScreen: (stepId) => {
    const m = editor.markers.byId.get(stepId);
    return m ? editor.view.toClient(m.group.position) : null;
  },
  handPose: () => (editor.hand ? editor.handPose() : null),
  frames: () => editor.view.frames ?? 0,
  /** The robot's drawn body (a URDF without visual geometry, scene.js addBody): per shape its
   * name, geometry type and parameters. */
  robotBody: () => {
    const out = [];
    editor.view.robot?.traverse((o) => {
      if (o.isMesh && o.name.startsWith('body:')) out.push({ name: o.name, type: o.geometry.type, ...o.geometry.parameters });
    });
    return out;
  },
  /** The table drawn in the 3D view: box size, centre [m] and the centre's screen point (or null). */
  table: () => {
    const t = editor.view.world.getObjectByName('table');
    if (!t) return null;
    const p = t.geometry.parameters;
    return { size: [p.width, p.height, p.depth], position: t.position.toArray(), screen: editor.view.toClient(t.position) };
  },
  menuOpen: () => editor.menu.isOpen,
};

editor.start().catch((err) => fatal(`Something went wrong: ${err.message}`));
