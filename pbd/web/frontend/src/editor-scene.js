// The open page's "observed scene": instead of a scene of the log, the objects as the robot sees
// them now, typed (or pasted) by the local user: one row per object with its id, size (l, w, h)
// and place (x, y, z, yaw in the base frame). It starts as a copy of a scene of the log (the one
// chosen, else the source's recorded scene), so "move the objects" is editing a few numbers.
// The server matches the source's landmarks to these objects live (one-to-one, L1 of the sizes
// < 0.075 m); an unmatched landmark refuses the open with a 422 that names the closest object,
// which this table then marks.

import { h, replace } from './panels.js';

const FIELDS = [
  ['l', 'length [m]'],
  ['w', 'width [m]'],
  ['h', 'height [m]'],
  ['x', 'x [m], forward'],
  ['y', 'y [m], to the left'],
  ['z', 'z [m], up'],
  ['yaw', 'yaw [deg] about z'],
];
const DEG = 180 / Math.PI;

const yawOf = (q) => Math.atan2(2 * (q[3] * q[2] + q[0] * q[1]), 1 - 2 * (q[1] * q[1] + q[2] * q[2]));
const fmt = (v, d = 3) => String(Number(v.toFixed(d)));

export class ObservedScene {
  constructor() {
    this.rows = []; // [{el, quat, yaw0}]
    this.enabled = h('input', { type: 'checkbox', id: 'observed-on' });
    this.sceneId = h('input', { type: 'text', id: 'observed-scene-id', size: 40, placeholder: 'e.g. kitchen/2026-12-17/moved', 'aria-label': 'name of the new scene' });
    this.json = h('textarea', { id: 'observed-json', rows: 3, cols: 60, placeholder: '[{"landmark_id": "box1", "dims": [0.075, 0.065, 0.07], "pose_base": [0.6, 0, 0.78, 0, 0, 0, 1]}]', 'aria-label': 'paste the objects as JSON' });
    this.table = h('tbody', {});
    const head = h('tr', {}, h('th', {}, 'object'), FIELDS.map(([, t]) => h('th', { scope: 'col' }, t)), h('th', {}, ''));
    this.box = h('fieldset', { class: 'observed-box', id: 'observed-box', hidden: true },
      h('legend', {}, 'The objects as the robot sees them now'),
      h('p', { class: 'hint' }, 'Move an object by changing its numbers. The demonstration\u2019s objects are matched to these by their size (within 7.5 cm in total).'),
      h('p', {}, h('label', {}, h('span', { class: 'q-label' }, 'Name of the new scene'), this.sceneId)),
      h('table', { class: 'observed-table' }, h('thead', {}, head), this.table),
      h('p', {},
        h('button', { type: 'button', id: 'observed-add', onclick: () => this.addRow({ landmark_id: `obj${this.rows.length + 1}`, dims: [0.075, 0.065, 0.07], pose_base: [0.6, 0, 0.8, 0, 0, 0, 1] }) }, 'Add an object'),
        ' ',
        h('button', { type: 'button', id: 'observed-paste', onclick: () => this.paste() }, 'Use the pasted JSON')),
      h('p', {}, this.json),
      h('p', { class: 'status', id: 'observed-status', role: 'status' }));
    this.status = this.box.querySelector('#observed-status');
    this.el = h('div', { class: 'observed' },
      h('p', {}, h('label', {}, this.enabled, ' The objects have moved: type where they are now (a new observed scene)')),
      this.box);
    this.sceneId.addEventListener('input', () => {
      this.sceneId.dataset.typed = '1';
    });
    this.enabled.addEventListener('change', () => {
      this.box.hidden = !this.enabled.checked;
    });
  }

  get on() {
    return this.enabled.checked;
  }

  /** Fills the table from a scene of the catalog ({scene_id, landmarks}); names the new scene. */
  startFrom(scene) {
    replace(this.table);
    this.rows = [];
    for (const lm of scene?.landmarks ?? []) this.addRow(lm);
    // a new id each time (a scene id is observed once): the base scene's, moved, and a clock tag
    if (scene && !this.sceneId.dataset.typed) this.sceneId.value = `${scene.scene_id}/moved-${Date.now().toString(36)}`;
    this.mark(null);
  }

  addRow(lm) {
    const q = lm.pose_base.slice(3);
    const yaw0 = fmt(yawOf(q) * DEG, 1);
    const vals = { l: lm.dims[0], w: lm.dims[1], h: lm.dims[2], x: lm.pose_base[0], y: lm.pose_base[1], z: lm.pose_base[2] };
    const k = this.rows.length;
    const id = h('input', { type: 'text', size: 8, value: lm.landmark_id, id: `observed-${k}-id`, 'aria-label': `object ${k + 1}: id` });
    const inputs = FIELDS.map(([f, t]) => h('input', { type: 'number', step: f === 'yaw' ? '1' : '0.005', value: f === 'yaw' ? yaw0 : fmt(vals[f]), id: `observed-${k}-${f}`, 'aria-label': `object ${k + 1}: ${t}`, dataset: { field: f } }));
    const row = { quat: q, yaw0, el: null };
    const remove = h('button', { type: 'button', title: 'remove this object', 'aria-label': `remove object ${k + 1}`, onclick: () => {
      row.el.remove();
      this.rows = this.rows.filter((r) => r !== row);
    } }, '\u00d7');
    row.el = h('tr', { dataset: { row: String(k) } }, h('td', {}, id), inputs.map((i) => h('td', {}, i)), h('td', {}, remove));
    this.rows.push(row);
    this.table.append(row.el);
  }

  paste() {
    let v;
    try {
      v = JSON.parse(this.json.value);
    } catch (err) {
      this.status.textContent = `The pasted text is not JSON: ${err.message}`;
      return;
    }
    if (!Array.isArray(v) || !v.every((o) => o && Array.isArray(o.dims) && o.dims.length === 3 && Array.isArray(o.pose_base) && o.pose_base.length === 7)) {
      this.status.textContent = 'Paste a list of {"landmark_id", "dims": [l, w, h], "pose_base": [x, y, z, qx, qy, qz, qw]}.';
      return;
    }
    replace(this.table);
    this.rows = [];
    for (const o of v) this.addRow({ landmark_id: String(o.landmark_id ?? ''), dims: o.dims.map(Number), pose_base: o.pose_base.map(Number) });
    this.status.textContent = `${v.length} object${v.length === 1 ? '' : 's'} from the pasted JSON.`;
  }

  /** {sceneId, observed} for POST /api/e/open; throws Error naming the field a person got wrong. */
  value() {
    const name = this.sceneId.value.trim();
    if (!name) throw new Error('Name the new scene.');
    if (!this.rows.length) throw new Error('The new scene needs at least one object.');
    const observed = this.rows.map((r, k) => {
      const get = (f) => r.el.querySelector(`[data-field="${f}"]`).value.trim();
      const num = (f) => {
        const v = Number(get(f));
        if (get(f) === '' || !Number.isFinite(v)) throw new Error(`Object ${k + 1}: ${FIELDS.find(([x]) => x === f)[1]} must be a number.`);
        return v;
      };
      const id = r.el.querySelector('input[type=text]').value.trim();
      const yaw = get('yaw');
      // an unchanged yaw keeps the object's recorded orientation (which may not be upright)
      const q = yaw === r.yaw0 ? r.quat : [0, 0, Math.sin(num('yaw') / DEG / 2), Math.cos(num('yaw') / DEG / 2)];
      return { landmark_id: id, dims: [num('l'), num('w'), num('h')], pose_base: [num('x'), num('y'), num('z'), ...q] };
    });
    return { sceneId: name, observed };
  }

  /** Marks the row of object `id` (the closest candidate of a refused match), or none. */
  mark(id) {
    for (const r of this.rows) {
      const rid = r.el.querySelector('input[type=text]').value.trim();
      r.el.classList.toggle('closest', id !== null && rid === id);
    }
  }
}
