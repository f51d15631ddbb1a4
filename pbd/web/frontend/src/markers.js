// The steps of a demonstration in the 3D view: one gripper marker per step (palm and fingers to
// scale, open or closed), its index label (same colour, facing the viewer, fanned out in eight
// directions), colours as the 2014 GUI (right arm yellow -> red, left arm light -> dark blue,
// unreachable grey, white on hover), the engine's reason on an unreachable marker, a thin grey
// line between consecutive steps of an arm and a thick green line from a landmark-relative step
// to its landmark. A selected step gets the 6-DoF gizmo (three.js TransformControls): arrows to
// move, rings to rotate, red / green / blue for x / y / z of the base frame.

import * as THREE from 'three';
import { TransformControls } from 'three/examples/jsm/controls/TransformControls.js';
import { poseParts, textSprite } from './scene.js';
import {
  CLOSED_GAP_M,
  FINGER_HEIGHT_M,
  FINGER_THICKNESS_M,
  GREY_UNREACHABLE,
  HOVER_WHITE,
  LABEL_FAN_SCREEN,
  LABEL_SCREEN,
  LANDMARK_LINK_GREEN,
  LANDMARK_LINK_RADIUS_M,
  PALM_LENGTH_M,
  PATH_GREY,
  PATH_RADIUS_M,
  REASON_SCREEN,
  TOOL_POINT_RADIUS_M,
  WRIST_RADIUS_M,
  gripperOf,
  rampRgb,
  rgbHex,
} from './style.js';

// Arrows (picker to 0.6 x size) end inside the rings (radius 0.5 x size, picker tube 0.1 x size),
// so a press picks one handle.
const TRANSLATE_GIZMO_SIZE = 0.8;
const ROTATE_GIZMO_SIZE = 1.3;
const CLICK_SLOP_PX = 5; // a press that moves less than this is a click, not an orbit

/** "right/3": the arm and the 1-based number a worker sees on the label. */
export const stepKey = (step) => `${step.arm}/${step.index + 1}`;

/** A short form of the engine's reason for the marker's tag; the full text is in the step list. */
export function shortReason(reason) {
  if (!reason) return 'unreachable';
  if (reason.kind === 'beyond_reach' && Number.isFinite(reason.by_m)) return `out of reach by ${reason.by_m.toFixed(2)} m`;
  if (reason.kind === 'joint_limit' && reason.joints?.length) {
    const j = reason.joints[0].replace(/^[rl]_/, '').replace(/_joint$/, '').replace(/_/g, ' ');
    return `${j} limit`;
  }
  return reason.text || 'unreachable';
}

/**
 * Gripper geometry to scale in its tool frame: the end-effector frame's axes (x: approach,
 * y: closing) moved to the tool point, where the gizmo sits; the end-effector origin is at
 * x = -toolOffset.
 */
export function gripperMeshes(g, open, material) {
  const gap = open ? g.maxOpening : CLOSED_GAP_M;
  const fingerStart = -g.fingerDepth;
  const fingerEnd = g.tipBeyond;
  const palmStart = fingerStart - PALM_LENGTH_M;
  const eeOrigin = -g.toolOffset;
  const meshes = [];
  const box = (x0, x1, y, wy, wz) => {
    const m = new THREE.Mesh(new THREE.BoxGeometry(x1 - x0, wy, wz), material);
    m.position.set((x0 + x1) / 2, y, 0);
    meshes.push(m);
  };
  box(palmStart, fingerStart, 0, gap + 2 * FINGER_THICKNESS_M, FINGER_HEIGHT_M * 1.6); // palm
  for (const s of [-1, 1]) box(fingerStart, fingerEnd, s * (gap / 2 + FINGER_THICKNESS_M / 2), FINGER_THICKNESS_M, FINGER_HEIGHT_M);
  if (palmStart - eeOrigin > 0.005) {
    const rod = new THREE.Mesh(new THREE.CylinderGeometry(WRIST_RADIUS_M, WRIST_RADIUS_M, palmStart - eeOrigin, 12), material);
    rod.rotation.z = -Math.PI / 2;
    rod.position.x = (palmStart + eeOrigin) / 2;
    meshes.push(rod);
  }
  const tool = new THREE.Mesh(new THREE.SphereGeometry(TOOL_POINT_RADIUS_M, 12, 8), material);
  meshes.push(tool);
  return meshes;
}

/** A cylinder from a to b (Vector3) of radius r; reused by setting its ends. */
function segment(r, color) {
  const m = new THREE.Mesh(new THREE.CylinderGeometry(r, r, 1, 8), new THREE.MeshBasicMaterial({ color }));
  m.userData.ends = (a, b) => {
    const d = b.clone().sub(a);
    m.scale.set(1, Math.max(d.length(), 1e-6), 1);
    m.position.copy(a).addScaledVector(d, 0.5);
    m.quaternion.setFromUnitVectors(new THREE.Vector3(0, 1, 0), d.normalize());
  };
  return m;
}

export class Markers {
  /**
   * @param {import('./scene.js').View} view
   * @param {{onSelect?: Function, onDragMove?: Function, onDragEnd?: Function}} hooks
   *   onSelect(stepId | null); onDragStart(stepId); onDragMove(stepId, pose) during a drag;
   *   onDragEnd(stepId, pose); onPick(stepId, event), when given, replaces select() on a click
   *   of a marker (the editor's shift / ctrl multi-selection); onContextMenu(stepId, event) on a
   *   right-click of a marker, when given. Poses: the end-effector's
   *   [x, y, z, qx, qy, qz, qw] in base_link.
   */
  constructor(view, hooks = {}) {
    this.view = view;
    this.hooks = hooks;
    this.group = new THREE.Group();
    this.group.name = 'markers';
    view.scene.add(this.group);
    this.byId = new Map(); // step_id -> marker record
    this.selected = null;
    this.hovered = null;
    this.dragging = null;
    this.editable = true;
    this.marked = new Set(); // steps drawn as selected besides `selected` (the editor's multi-selection)
    this.offsetSnap = null; // [m] when set, a drag moves by whole multiples of it (from the drag start)
    this.filter = () => true;
    this._gizmos();
    this._pointer();
    view.onFrame.push(() => this._placeLabels());
  }

  _gizmos() {
    const { camera, renderer, scene, orbit } = this.view;
    const make = (mode, size, drop) => {
      const c = new TransformControls(camera, renderer.domElement);
      c.setMode(mode);
      c.setSpace('world');
      c.setSize(size);
      for (const kind of ['gizmo', 'picker']) {
        const group = c._gizmo[kind][mode];
        for (const child of [...group.children]) if (drop.includes(child.name)) group.remove(child);
      }
      scene.add(c.getHelper());
      c.addEventListener('change', () => this.view.requestRender());
      return c;
    };
    this.translate = make('translate', TRANSLATE_GIZMO_SIZE, ['XYZ', 'XY', 'YZ', 'XZ']);
    this.rotate = make('rotate', ROTATE_GIZMO_SIZE, ['E', 'XYZE']);
    for (const [c, other] of [[this.translate, this.rotate], [this.rotate, this.translate]]) {
      c.addEventListener('mouseDown', () => {
        other.enabled = false;
        orbit.enabled = false;
        this._dragStart = c.object ? c.object.position.clone() : null;
        this.dragging = this.selected;
        if (this.dragging) this.hooks.onDragStart?.(this.dragging);
      });
      c.addEventListener('objectChange', () => {
        if (this.offsetSnap && c === this.translate && c.object && this._dragStart) {
          // TransformControls' own snap rounds the absolute position; this rounds the offset
          const o = c.object.position.clone().sub(this._dragStart).divideScalar(this.offsetSnap).round();
          c.object.position.copy(this._dragStart).addScaledVector(o, this.offsetSnap);
        }
        if (this.dragging) {
          this._layoutLines();
          this.hooks.onDragMove?.(this.dragging, this.eePose(this.dragging));
        }
      });
      c.addEventListener('mouseUp', () => {
        other.enabled = this.editable;
        orbit.enabled = true;
        const id = this.dragging;
        this.dragging = null;
        if (id) this.hooks.onDragEnd?.(id, this.eePose(id));
      });
    }
  }

  _pointer() {
    const el = this.view.renderer.domElement;
    const ray = new THREE.Raycaster();
    let down = null;
    const pick = (event) => {
      ray.setFromCamera(this.view.ndc(event), this.view.camera);
      const targets = [];
      for (const m of this.byId.values()) if (m.group.visible) targets.push(...m.meshes, m.label);
      const hit = ray.intersectObjects(targets, false)[0];
      return hit ? hit.object.userData.stepId : null;
    };
    el.addEventListener('pointermove', (e) => {
      if (this.dragging || e.buttons) return;
      const over = this.translate.axis || this.rotate.axis ? null : pick(e);
      if (over !== this.hovered) {
        this.hovered = over;
        el.classList.toggle('pointer', over !== null);
        this._paintAll();
      }
    });
    el.addEventListener('pointerdown', (e) => {
      down = [e.clientX, e.clientY];
    });
    el.addEventListener('pointerup', (e) => {
      if (!down || this.dragging) return;
      const moved = Math.hypot(e.clientX - down[0], e.clientY - down[1]);
      down = null;
      if (moved > CLICK_SLOP_PX || this.translate.dragging || this.rotate.dragging) return;
      const id = pick(e);
      if (e.button === 2 && this.hooks.onContextMenu) {
        if (id) this.hooks.onContextMenu(id, e); // a right-click (not a right-drag pan) on a marker
      } else if (id && this.hooks.onPick) this.hooks.onPick(id, e);
      else if (id) this.select(id);
    });
  }

  /** Builds every marker of DEMO (pbd/web/API.md) with the reachability of TASK. */
  setTask(task) {
    for (const m of this.byId.values()) this._disposeMarker(m);
    this.byId.clear();
    this.group.clear();
    this.selected = null;
    this.translate.detach();
    this.rotate.detach();
    const gripper = gripperOf(task.scene?.robot);
    this.gripper = gripper;
    for (const step of task.demo.steps) {
      const material = new THREE.MeshStandardMaterial({ color: 0xffffff, roughness: 0.5, metalness: 0.1 });
      const group = new THREE.Group();
      const meshes = gripperMeshes(gripper, step.gripper !== 'closed', material);
      for (const mesh of meshes) {
        mesh.userData.stepId = step.step_id;
        group.add(mesh);
      }
      group.name = `step:${step.step_id}`;
      const label = textSprite(String(step.index + 1), { height: LABEL_SCREEN, background: '#ffffff', color: '#111111' });
      label.userData.stepId = step.step_id;
      const path = segment(PATH_RADIUS_M, PATH_GREY);
      const link = segment(LANDMARK_LINK_RADIUS_M, LANDMARK_LINK_GREEN);
      this.group.add(group, label, path, link);
      this.byId.set(step.step_id, { step, group, meshes, material, label, path, link, reason: null, reasonTag: null, reachable: true });
    }
    this.update(task);
  }

  /** New poses and reachability from a TASK answer; the marker being dragged keeps its pose. */
  update(task) {
    const reach = new Map((task.reachability ?? []).map((r) => [r.step_id, r]));
    for (const step of task.demo.steps) {
      const m = this.byId.get(step.step_id);
      if (!m) continue;
      m.step = step;
      if (this.dragging !== step.step_id) this._setEePose(m, step.pose_base);
      const r = reach.get(step.step_id);
      m.reachable = r ? r.reachable : true;
      m.fullReason = m.reachable ? null : (r?.reason ?? null);
      const reason = m.reachable ? null : shortReason(r?.reason);
      if (reason !== m.reason) {
        if (m.reasonTag) this._disposeSprite(m.reasonTag);
        m.reasonTag = reason ? textSprite(reason, { height: REASON_SCREEN, background: '#fff3f3', color: '#b00020', border: '#b00020' }) : null;
        if (m.reasonTag) {
          m.reasonTag.userData.stepId = step.step_id;
          this.group.add(m.reasonTag);
        }
        m.reason = reason;
      }
    }
    this._rampColours();
    this._layoutLines();
    this.applyFilter();
  }

  _rampColours() {
    for (const arm of ['right', 'left']) {
      const steps = [...this.byId.values()].filter((m) => m.step.arm === arm).sort((a, b) => a.step.index - b.step.index);
      steps.forEach((m, k) => {
        m.ramp = rgbHex(rampRgb(arm, k, steps.length));
      });
    }
    this._paintAll();
  }

  colourOf(m) {
    if (this.hovered === m.step.step_id) return HOVER_WHITE;
    return m.reachable ? m.ramp : GREY_UNREACHABLE;
  }

  _paintAll() {
    this.view.requestRender();
    for (const m of this.byId.values()) {
      const c = this.colourOf(m);
      m.material.color.setHex(c);
      const on = this.selected === m.step.step_id || this.marked.has(m.step.step_id);
      m.material.emissive.setHex(on ? 0x333333 : 0x000000);
      m.label.material.color.setHex(c);
    }
  }

  /** A marker's group is its tool frame; the API speaks of the end-effector pose behind it. */
  _setEePose(m, pose) {
    const [p, q] = poseParts(pose);
    m.group.quaternion.copy(q);
    m.group.position.copy(p).add(new THREE.Vector3(this.gripper.toolOffset, 0, 0).applyQuaternion(q));
  }

  /** Draws a step at `pose` (end-effector in base_link) until the next update; lines follow. */
  setStepPose(stepId, pose) {
    const m = this.byId.get(stepId);
    if (!m) return;
    this._setEePose(m, pose);
    this._layoutLines();
  }

  /** Steps drawn as selected besides the gizmo's one (a Set of step ids). */
  setMarked(ids) {
    this.marked = new Set(ids);
    this._paintAll();
  }

  /** Puts the gizmo on `object` (any Object3D, e.g. a free gripper) instead of a step; null: back. */
  attachGizmo(object) {
    for (const c of [this.translate, this.rotate]) {
      if (object && this.editable) c.attach(object);
      else c.detach();
    }
    this.view.requestRender();
  }

  /** [x, y, z, qx, qy, qz, qw] of the step's end-effector in base_link, as drawn now. */
  eePose(stepId) {
    const g = this.byId.get(stepId).group;
    const p = g.position.clone().sub(new THREE.Vector3(this.gripper.toolOffset, 0, 0).applyQuaternion(g.quaternion));
    const q = g.quaternion;
    return [p.x, p.y, p.z, q.x, q.y, q.z, q.w];
  }

  toolPoint(m) {
    return m.group.position.clone();
  }

  _layoutLines() {
    this.view.requestRender();
    const arms = { right: [], left: [] };
    for (const m of this.byId.values()) (arms[m.step.arm] ??= []).push(m);
    for (const list of Object.values(arms)) {
      list.sort((a, b) => a.step.index - b.step.index);
      list.forEach((m, k) => {
        const next = list[k + 1];
        m.path.visible = Boolean(next) && m.group.visible && next.group.visible;
        if (next) m.path.userData.ends(this.toolPoint(m), this.toolPoint(next));
      });
    }
    for (const m of this.byId.values()) {
      const f = m.step.frame;
      const box = f?.kind === 'landmark' ? this.view.landmarks.get(f.landmark_id) : null;
      m.link.visible = Boolean(box) && m.group.visible;
      if (box) m.link.userData.ends(this.toolPoint(m), box.position);
    }
  }

  /** Index labels fan out in eight directions in the view plane, so clustered labels separate. */
  _placeLabels() {
    const cam = this.view.camera;
    const right = new THREE.Vector3().setFromMatrixColumn(cam.matrixWorld, 0);
    const up = new THREE.Vector3().setFromMatrixColumn(cam.matrixWorld, 1);
    const perScreen = 2 * Math.tan((cam.fov * Math.PI) / 360); // view height per metre of depth
    for (const m of this.byId.values()) {
      const a = ((m.step.index % 8) * Math.PI) / 4 + Math.PI / 4;
      const t = this.toolPoint(m);
      const metresPerScreen = t.distanceTo(cam.position) * perScreen;
      const off = right.clone().multiplyScalar(Math.cos(a)).addScaledVector(up, Math.sin(a));
      m.label.position.copy(t).addScaledVector(off, LABEL_FAN_SCREEN * metresPerScreen);
      if (m.reasonTag) m.reasonTag.position.copy(m.label.position).addScaledVector(up, -0.6 * (LABEL_SCREEN + REASON_SCREEN) * metresPerScreen);
    }
    this._declutterReasons();
  }

  /**
   * Reason tags that would overlap on screen: the selected or hovered step's tag wins, then the
   * lower step number; a hidden tag shows when its step is hovered or selected (and the list
   * always has every reason).
   */
  _declutterReasons() {
    const cam = this.view.camera;
    const aspect = cam.aspect || 1;
    const rank = (m) => (m.step.step_id === this.selected ? 0 : m.step.step_id === this.hovered ? 1 : 2);
    const tagged = [...this.byId.values()].filter((m) => m.reasonTag && m.group.visible);
    tagged.sort((a, b) => rank(a) - rank(b) || a.step.index - b.step.index);
    const placed = [];
    for (const m of tagged) {
      const p = m.reasonTag.position.clone().project(cam);
      const h = REASON_SCREEN * 2; // NDC spans 2 per view height
      const w = (h * m.reasonTag.scale.x) / m.reasonTag.scale.y / aspect;
      const box = [p.x - w / 2, p.y - h / 2, p.x + w / 2, p.y + h / 2];
      const clash = placed.some((b) => box[0] < b[2] && b[0] < box[2] && box[1] < b[3] && b[1] < box[3]);
      m.reasonTag.visible = !clash;
      if (!clash) placed.push(box);
    }
  }

  /** Visibility: `filter(marker)` -> bool; the selected step stays visible. */
  setFilter(filter) {
    this.filter = filter;
    this.applyFilter();
  }

  applyFilter() {
    for (const m of this.byId.values()) {
      const v = this.filter(m) || m.step.step_id === this.selected;
      m.group.visible = v;
      m.label.visible = v;
      if (m.reasonTag) m.reasonTag.visible = v;
    }
    this._declutterReasons();
    this._layoutLines();
  }

  /** Neighbours of the selected step: the steps just before and after it on its arm. */
  neighbours(stepId) {
    const m = this.byId.get(stepId);
    if (!m) return new Set();
    const arm = [...this.byId.values()].filter((x) => x.step.arm === m.step.arm).sort((a, b) => a.step.index - b.step.index);
    const k = arm.indexOf(m);
    return new Set([arm[k - 1], arm[k], arm[k + 1]].filter(Boolean).map((x) => x.step.step_id));
  }

  select(stepId) {
    if (stepId === this.selected) return;
    this.selected = stepId && this.byId.has(stepId) ? stepId : null;
    const m = this.selected ? this.byId.get(this.selected) : null;
    for (const c of [this.translate, this.rotate]) {
      if (m && this.editable) c.attach(m.group);
      else c.detach();
    }
    this._paintAll();
    this.applyFilter();
    this.hooks.onSelect?.(this.selected);
  }

  setEditable(editable) {
    this.editable = editable;
    this.translate.enabled = editable;
    this.rotate.enabled = editable;
    const s = this.selected;
    this.selected = null;
    this.select(s);
  }

  focusSelected() {
    const m = this.selected && this.byId.get(this.selected);
    if (m) this.view.focusOn(this.toolPoint(m));
  }

  /**
   * Test hook: client [x, y] of a gizmo handle of the selected step or of the object the gizmo
   * is attached to ('x' | 'y' | 'z'; mode 'translate' for the arrow, 'rotate' for the ring),
   * from the handle's picker mesh as drawn for the current camera, and the client offset
   * [dx, dy] that drags it by `delta`: metres along the axis for an arrow (the handle's own
   * projected displacement), radians about the axis for a ring (right-handed, base frame).
   */
  gizmoHandleScreen(axis, mode = 'translate', delta = 0) {
    const c = mode === 'rotate' ? this.rotate : this.translate;
    if (!c.object) return null; // a selected step's marker, or whatever attachGizmo put it on
    const helper = c.getHelper();
    helper.updateMatrixWorld(true);
    const name = axis.toUpperCase();
    const dir = new THREE.Vector3(name === 'X' ? 1 : 0, name === 'Y' ? 1 : 0, name === 'Z' ? 1 : 0);
    const origin = c.object.position.clone();
    if (mode === 'rotate') return this._ringHandleScreen(c, name, dir, delta);
    let best = null;
    for (const mesh of c._gizmo.picker[mode].children) {
      if (mesh.name !== name) continue;
      mesh.geometry.computeBoundingBox();
      // the arrow's head (0.5 of the picker's 0.6 along its axis, in gizmo units): away from the
      // origin, where the other axes' pickers do not reach
      const local = mesh.geometry.boundingBox.getCenter(new THREE.Vector3());
      const k = 'XYZ'.indexOf(name);
      const head = new THREE.Vector3();
      head.setComponent(k, Math.sign(local.getComponent(k)) * 0.5);
      head.applyMatrix4(mesh.matrixWorld);
      const score = this.view.toClient(head).reduce((s, v, i) => s + (v - this.view.toClient(origin)[i]) ** 2, 0);
      if (!best || score > best.score) best = Object.assign(head, { score }); // the longer on screen
    }
    if (!best) return null;
    const [hx, hy] = this.view.toClient(best);
    // the pointer moves from the handle to where the handle goes (same depth: the drag plane
    // through the axis maps that screen offset to exactly `delta` along it)
    const [tx, ty] = this.view.toClient(best.clone().addScaledVector(dir, delta));
    return { x: hx, y: hy, dx: tx - hx, dy: ty - hy };
  }

  /**
   * A ring's handle for `gizmoHandleScreen`: the point of the ring's centre line (the picker
   * torus, radius 0.5 in gizmo units) farthest from the gizmo's centre on screen among those
   * where the pointer picks this ring and nothing else (no arrow of the other gizmo, no other
   * ring); and the drag that turns it by `angle`. TransformControls turns a ring by the
   * pointer's travel on the camera-facing plane through the gizmo along (axis x eye), 20 rad
   * per unit of travel per metre of camera distance, wherever the ring was grabbed: so the
   * drag goes across the ring's axis on screen, not along it.
   */
  _ringHandleScreen(c, name, axis, angle) {
    const mesh = c._gizmo.picker.rotate.children.find((m) => m.name === name);
    if (!mesh) return null;
    const cam = this.view.camera;
    const centre = c.object.getWorldPosition(new THREE.Vector3());
    const [cx, cy] = this.view.toClient(centre);
    const rect = this.view.renderer.domElement.getBoundingClientRect();
    const ray = new THREE.Raycaster();
    const firstVisible = (root) => ray.intersectObject(root, true).find((h) => h.object.visible) ?? null;
    const picks = (x, y) => {
      ray.setFromCamera(new THREE.Vector2(((x - rect.left) / rect.width) * 2 - 1, -((y - rect.top) / rect.height) * 2 + 1), cam);
      const hit = firstVisible(c._gizmo.picker.rotate);
      if (!hit || hit.object !== mesh) return false;
      return this.translate === c || !this.translate.object || !firstVisible(this.translate._gizmo.picker.translate);
    };
    // two unit vectors across the axis, for the ring's centre line in world coordinates
    const u = new THREE.Vector3(1, 0, 0).cross(axis);
    if (u.lengthSq() < 1e-9) u.set(0, 1, 0).cross(axis);
    u.normalize();
    const v = axis.clone().cross(u).normalize();
    const r = 0.5 * new THREE.Vector3().setFromMatrixScale(mesh.matrixWorld).x;
    let best = null;
    for (let k = 0; k < 72; k += 1) {
      const a = (k * Math.PI) / 36;
      const p = centre.clone().addScaledVector(u, r * Math.cos(a)).addScaledVector(v, r * Math.sin(a));
      const [x, y] = this.view.toClient(p);
      const far = (x - cx) ** 2 + (y - cy) ** 2;
      if ((!best || far > best.far) && x > rect.left && x < rect.right && y > rect.top && y < rect.bottom && picks(x, y)) best = { x, y, far };
    }
    if (!best) return null;
    // where the pointer's ray meets the drag plane (facing the camera, through the gizmo)
    const normal = cam.getWorldDirection(new THREE.Vector3());
    const plane = new THREE.Plane().setFromNormalAndCoplanarPoint(normal, centre);
    ray.setFromCamera(new THREE.Vector2(((best.x - rect.left) / rect.width) * 2 - 1, -((best.y - rect.top) / rect.height) * 2 + 1), cam);
    const start = ray.ray.intersectPlane(plane, new THREE.Vector3());
    if (!start) return null;
    const eye = cam.position.clone().sub(centre).normalize();
    const across = axis.clone().cross(eye).normalize();
    const travel = (angle * cam.position.distanceTo(centre)) / 20; // TransformControls' ROTATION_SPEED
    const inPlane = across.clone().addScaledVector(normal, -across.dot(normal)); // on the plane, same reach along `across`
    const end = start.clone().addScaledVector(inPlane, travel / Math.max(inPlane.dot(across), 1e-6));
    const [ex, ey] = this.view.toClient(end);
    const [sx, sy] = this.view.toClient(start);
    return { x: best.x, y: best.y, dx: ex - sx, dy: ey - sy };
  }

  _disposeSprite(s) {
    s.material.map?.dispose();
    s.material.dispose();
    s.removeFromParent();
  }

  _disposeMarker(m) {
    for (const mesh of m.meshes) mesh.geometry.dispose();
    m.material.dispose();
    this._disposeSprite(m.label);
    if (m.reasonTag) this._disposeSprite(m.reasonTag);
  }
}
