// The instructions page: what the robot should do in each action, and the seed executing, as an
// in-page animation: each arm's gripper (to scale, opening and closing as recorded) moves from
// step to step through the seed's poses in its own scene, over the seed's markers.

import * as THREE from 'three';
import { Markers } from './markers.js';
import { h, replace } from './panels.js';
import { View, poseParts } from './scene.js';
import { CLOSED_GAP_M, DEMO_SECONDS_PER_STEP, FINGER_HEIGHT_M, FINGER_THICKNESS_M, PALM_LENGTH_M, gripperOf } from './style.js';

const PAUSE_STEPS = 1; // the animation rests this many step times at the end before it restarts

/** A translucent gripper whose finger gap can be set: the seed's "robot hand" in the animation. */
function ghostGripper(g) {
  const material = new THREE.MeshStandardMaterial({ color: 0x3d3d3d, roughness: 0.4, transparent: true, opacity: 0.85 });
  const root = new THREE.Group();
  const palm = new THREE.Mesh(new THREE.BoxGeometry(PALM_LENGTH_M, 1, FINGER_HEIGHT_M * 1.6), material);
  palm.position.x = g.toolOffset - g.fingerDepth - PALM_LENGTH_M / 2;
  const fingers = [-1, 1].map((s) => {
    const f = new THREE.Mesh(new THREE.BoxGeometry(g.fingerDepth + g.tipBeyond, FINGER_THICKNESS_M, FINGER_HEIGHT_M), material);
    f.position.x = g.toolOffset + (g.tipBeyond - g.fingerDepth) / 2;
    f.userData.side = s;
    return f;
  });
  root.add(palm, ...fingers);
  root.userData.setGap = (gap) => {
    palm.scale.y = gap + 2 * FINGER_THICKNESS_M;
    for (const f of fingers) f.position.y = f.userData.side * (gap / 2 + FINGER_THICKNESS_M / 2);
  };
  return root;
}

export class Instructions {
  constructor(container, data, { preview, onDone, tasksPerAction = 5 }) {
    this.data = data;
    this.container = container;
    this.onDone = onDone;
    this.preview = preview;
    this.viewBox = h('div', { class: 'demo-view', id: 'demo-view' });
    this.text = h('div', { class: 'demo-text' });
    this.tabs = h('div', { class: 'demo-tabs', role: 'tablist' });
    this.start = h('button', { type: 'button', class: 'primary', id: 'start-tasks', disabled: preview, onclick: () => this.finish() }, preview ? 'Accept the HIT to start' : 'Start the tasks');
    this.status = h('p', { class: 'status', role: 'status' });
    replace(
      container,
      h(
        'div',
        { class: 'instructions' },
        h('div', { class: 'demo-left' }, this.tabs, this.viewBox, h('p', { class: 'caption' }, 'The seed demonstration executing: the dark gripper moves through the recorded poses in order; coloured markers are the poses, numbered by step.')),
        h(
          'aside',
          { class: 'demo-right' },
          h('h1', {}, 'Help the robot reach'),
          h('p', {}, 'A robot was shown how to do three actions. In new arrangements of the objects some of its gripper poses are out of its reach (grey). Move those poses, with the arrows and rings around a selected pose, until every pose is reachable, while keeping the action correct.'),
          h('p', {}, `You get ${tasksPerAction === 1 ? 'one arrangement' : `${tasksPerAction} arrangements`} per action. For each, say whether you think the robot will now succeed. The system cannot check success for you.`),
          this.text,
          this.start,
          this.status,
        ),
      ),
    );
    this.view = new View(this.viewBox);
    this.view.animating = true; // the seed's gripper moves
    this.markers = new Markers(this.view);
    this.markers.setEditable(false);
    this.ghosts = [];
    this.t = 0;
    this.view.onFrame.push((dt) => this.animate(dt));
    const actions = data.actions ?? [];
    replace(
      this.tabs,
      actions.map((a, k) => h('button', { type: 'button', role: 'tab', class: 'demo-tab', dataset: { action: a.action }, onclick: () => this.show(k) }, `Action ${a.action}`)),
    );
    if (actions.length) this.show(0);
  }

  async show(k) {
    const a = this.data.actions[k];
    for (const b of this.tabs.children) b.setAttribute('aria-selected', b.dataset.action === String(a.action) ? 'true' : 'false');
    replace(this.text, h('h2', {}, `Action ${a.action}`), h('p', { class: 'action-description' }, a.description ?? ''));
    const g = gripperOf(a.scene?.robot);
    this.gripper = g;
    for (const gh of this.ghosts) gh.root.removeFromParent();
    const steps = a.demo?.steps ?? [];
    this.markers.setTask({ scene: a.scene, demo: a.demo, reachability: steps.map((s) => ({ step_id: s.step_id, reachable: true })) });
    const arms = ['right', 'left'].map((arm) => steps.filter((s) => s.arm === arm).sort((x, y) => x.index - y.index)).filter((l) => l.length);
    this.ghosts = arms.map((list) => {
      const root = ghostGripper(g);
      this.view.scene.add(root);
      return { root, steps: list };
    });
    this.length = Math.max(1, ...arms.map((l) => l.length));
    this.t = 0;
    await this.view.setScene(a.scene);
    this.markers.update({ scene: a.scene, demo: a.demo, reachability: [] });
  }

  animate(dt) {
    const period = (this.length + PAUSE_STEPS) * DEMO_SECONDS_PER_STEP;
    this.t = (this.t + dt) % period;
    const s = Math.min(this.t / DEMO_SECONDS_PER_STEP, this.length - 1);
    for (const { root, steps } of this.ghosts) {
      const k = Math.min(Math.floor(s), steps.length - 1);
      const next = Math.min(k + 1, steps.length - 1);
      const f = Math.min(1, s - k);
      const [p0, q0] = poseParts(steps[k].pose_base);
      const [p1, q1] = poseParts(steps[next].pose_base);
      root.position.copy(p0.lerp(p1, f));
      root.quaternion.copy(q0.slerp(q1, f));
      const gap = (st) => (st.gripper === 'closed' ? CLOSED_GAP_M : this.gripper.maxOpening);
      root.userData.setGap(gap(steps[k]) + (gap(steps[next]) - gap(steps[k])) * f);
    }
  }

  async finish() {
    this.start.disabled = true;
    this.status.textContent = 'Starting\u2026';
    try {
      await this.onDone();
    } catch (err) {
      this.status.textContent = `Could not start: ${err.message}`;
      this.start.disabled = false;
    }
  }

  dispose() {
    this.view.dispose();
  }
}
