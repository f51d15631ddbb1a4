// The PbD+A editor's list view (the adaptation paper's Fig. 2c): one row per step with its
// number, arm, frame (robot base, a landmark, the previous step), gripper state and
// reachability on the chosen robot (grey with the engine's reason when unreachable). Rows are a
// multi-select listbox: click selects one, shift-click a range, ctrl-click (cmd-click) adds or
// removes one; the keyboard does the same (up / down, shift+up / down, space, ctrl+A). Dragging
// rows (the selection, when the pressed row is in it) to a new place reorders them: one
// gesture, reported once on release. This module draws and reports; editor.js talks to the
// server.

import { shortReason } from './markers.js';
import { h, replace } from './panels.js';

const DRAG_START_PX = 6; // a press that moves less than this vertically is a click
const EDGE_PX = 18; // a drag this close to the list's top or bottom edge scrolls it

/** "box1", "robot base", "previous step (3)": a step's frame as a person reads it. */
export function frameText(step, numberOf) {
  const f = step.frame ?? { kind: 'base' };
  if (f.kind === 'landmark') return `landmark ${f.landmark_label ?? f.landmark_id}`;
  if (f.kind === 'previous') return 'previous step';
  if (f.kind === 'step') return `step ${numberOf(f.step_id) ?? f.step_id}`;
  return 'robot base';
}

export class StepList {
  /**
   * @param {HTMLElement} container
   * @param {{onSelection: Function, onReorder: Function, onActivate?: Function}} hooks
   *   onSelection(ids, primary) after any change of the selection; onReorder(arm, orderedIds,
   *   movedIds) when rows were dropped at a new place; onActivate(id) on Enter (focus the view);
   *   onContextMenu(id, {x, y}) on a right-click, the ContextMenu key or Shift+F10 on a row.
   */
  constructor(container, hooks) {
    this.container = container;
    this.hooks = hooks;
    this.rows = []; // [{step, reachable, reason, colour}] in list order
    this.selected = []; // step ids, in the order they were added (the first is the gizmo's)
    this.anchor = null; // the row a shift-click range starts from
    this.cursor = null; // the row with keyboard focus
    this.readOnly = false;
    this.list = h('ul', { class: 'step-list editor-steps', role: 'listbox', 'aria-multiselectable': 'true', 'aria-label': 'steps of the demonstration', tabindex: '-1' });
    replace(container, this.list);
    this.list.addEventListener('keydown', (e) => this._key(e));
    // right-click on a row (or the ContextMenu key / Shift+F10 on the focused one): the frame menu
    this.list.addEventListener('contextmenu', (e) => {
      const row = e.target.closest('[role=option]');
      if (!row || !this.hooks.onContextMenu) return;
      e.preventDefault();
      const byKey = e.button !== 2 && e.clientX === 0 && e.clientY === 0;
      this._menu(row.dataset.stepId, byKey ? null : { x: e.clientX, y: e.clientY });
    });
    this._dragging();
  }

  get primary() {
    return this.selected[0] ?? null;
  }

  ids() {
    return this.rows.map((r) => r.step.step_id);
  }

  numberOf(id) {
    const r = this.rows.find((x) => x.step.step_id === id);
    return r ? r.number : null;
  }

  /** rows: [{step, reachable, reason, colour}] in execution order (per arm, as the server lists). */
  setRows(rows) {
    this.rows = rows.map((r, k) => ({ ...r, number: k + 1 }));
    const known = new Set(this.ids());
    this.selected = this.selected.filter((id) => known.has(id));
    if (!known.has(this.anchor)) this.anchor = this.selected.at(-1) ?? null;
    if (!known.has(this.cursor)) this.cursor = this.selected.at(-1) ?? this.rows[0]?.step.step_id ?? null;
    this.render();
  }

  render() {
    const hadFocus = this.list.contains(document.activeElement);
    const sel = new Set(this.selected);
    const arms = new Set(this.rows.map((r) => r.step.arm));
    const header = h(
      'li',
      { class: 'editor-row editor-head', role: 'presentation', 'aria-hidden': 'true' },
      h('span', {}, ''),
      h('span', {}, '#'),
      arms.size > 1 ? h('span', {}, 'arm') : h('span', {}, 'arm'),
      h('span', {}, 'frame'),
      h('span', {}, 'gripper'),
      h('span', {}, 'reachable?'),
    );
    const items = this.rows.map((r) => {
      const id = r.step.step_id;
      const swatch = h('span', { class: `swatch ${r.reachable ? '' : 'grey'}`, 'aria-hidden': 'true' });
      if (r.reachable && r.colour !== undefined) swatch.style.backgroundColor = `#${r.colour.toString(16).padStart(6, '0')}`;
      const frame = frameText(r.step, (sid) => this.numberOf(sid));
      const reach = r.reachable ? 'reachable' : `unreachable: ${r.reason?.text || shortReason(r.reason)}`;
      const label = `step ${r.number}, ${r.step.arm} arm, frame ${frame}, gripper ${r.step.gripper}, ${reach}`;
      return h(
        'li',
        {
          role: 'option',
          id: `row-${id}`,
          class: ['editor-row', r.reachable ? 'reachable' : 'unreachable', sel.has(id) && 'selected', id === this.primary && 'primary', id === this.cursor && 'cursor'].filter(Boolean).join(' '),
          'aria-selected': sel.has(id) ? 'true' : 'false',
          'aria-label': label,
          title: label,
          tabindex: id === this.cursor ? '0' : '-1',
          dataset: { stepId: id, number: String(r.number), arm: r.step.arm },
        },
        h('span', { class: 'grip', title: 'drag to reorder', 'aria-hidden': 'true' }, '\u2261'),
        h('span', { class: 'row-number' }, swatch, String(r.number)),
        h('span', { class: 'row-arm' }, r.step.arm),
        h('span', { class: 'row-frame', dataset: { frame: r.step.frame?.kind ?? 'base' } }, frame),
        h('span', { class: `row-gripper ${r.step.gripper}` }, r.step.gripper === 'closed' ? 'closed' : 'open'),
        h('span', { class: 'row-reach' }, r.reachable ? '\u2713 reachable' : `\u2717 ${r.reason?.text || shortReason(r.reason)}`),
      );
    });
    if (!items.length) items.push(h('li', { class: 'editor-empty', role: 'presentation' }, 'No steps yet: place the hand and record one.'));
    this.list.replaceChildren(header, ...items);
    const cur = this.cursor && this.list.querySelector(`[data-step-id="${CSS.escape(this.cursor)}"]`);
    if (cur) cur.scrollIntoView({ block: 'nearest' });
    if (cur && hadFocus) cur.focus();
  }

  /** Selects `ids` (the first gets the gizmo) without telling the hooks (the markers did it). */
  setSelection(ids, { notify = true } = {}) {
    const known = new Set(this.ids());
    this.selected = [...new Set(ids)].filter((id) => known.has(id));
    if (this.selected.length) {
      this.cursor = this.selected.at(-1);
      this.anchor = this.selected.at(-1);
    }
    this.render();
    if (notify) this.hooks.onSelection(this.selected, this.primary);
  }

  /** A click or key on row `id` with the modifiers of `e` (shift: range, ctrl / cmd: toggle). */
  pick(id, e = {}) {
    const order = this.ids();
    if (e.shiftKey && this.anchor && order.includes(this.anchor)) {
      const a = order.indexOf(this.anchor);
      const b = order.indexOf(id);
      const range = order.slice(Math.min(a, b), Math.max(a, b) + 1);
      const base = e.ctrlKey || e.metaKey ? this.selected : [];
      const prim = this.selected[0];
      let sel = [...new Set([...base, ...range])];
      if (prim && sel.includes(prim)) sel = [prim, ...sel.filter((x) => x !== prim)]; // keeps the gizmo
      this.selected = sel;
      this.cursor = id;
    } else if (e.ctrlKey || e.metaKey) {
      this.selected = this.selected.includes(id) ? this.selected.filter((x) => x !== id) : [...this.selected, id];
      this.anchor = id;
      this.cursor = id;
    } else {
      this.selected = [id];
      this.anchor = id;
      this.cursor = id;
    }
    this.render();
    this.hooks.onSelection(this.selected, this.primary);
  }

  selectAll() {
    this.selected = this.ids();
    this.anchor = this.selected[0] ?? null;
    this.render();
    this.hooks.onSelection(this.selected, this.primary);
  }

  focus() {
    (this.list.querySelector('[tabindex="0"]') ?? this.list).focus();
  }

  _key(e) {
    const order = this.ids();
    if (!order.length) return;
    const k = Math.max(0, order.indexOf(this.cursor));
    const mod = e.ctrlKey || e.metaKey;
    if ((e.key === 'ArrowDown' || e.key === 'ArrowUp') && !e.altKey) {
      e.preventDefault();
      const next = order[Math.min(order.length - 1, Math.max(0, k + (e.key === 'ArrowDown' ? 1 : -1)))];
      if (mod && !e.shiftKey) {
        this.cursor = next; // move the focus only; space adds it
        this.render();
      } else {
        this.pick(next, { shiftKey: e.shiftKey });
      }
    } else if (e.key === 'Home' || e.key === 'End') {
      e.preventDefault();
      this.pick(e.key === 'Home' ? order[0] : order.at(-1), { shiftKey: e.shiftKey });
    } else if (e.key === ' ') {
      e.preventDefault();
      this.pick(order[k], { ctrlKey: true });
    } else if (mod && e.key.toLowerCase() === 'a') {
      e.preventDefault();
      this.selectAll();
    } else if (e.key === 'ContextMenu' || (e.shiftKey && e.key === 'F10')) {
      e.preventDefault(); // (no native contextmenu event after it: opened here once)
      if (this.hooks.onContextMenu) this._menu(order[k], null);
    } else if (e.key === 'Enter') {
      e.preventDefault();
      this.hooks.onActivate?.(order[k]);
    } else if (e.altKey && (e.key === 'ArrowUp' || e.key === 'ArrowDown') && !this.readOnly) {
      e.preventDefault();
      this._nudge(e.key === 'ArrowUp' ? -1 : 1);
    }
  }

  /** The row's menu at `at` (client px), or under the row's number (from the keyboard). */
  _menu(id, at) {
    let where = at;
    if (!where) {
      const r = this.list.querySelector(`[data-step-id="${CSS.escape(id)}"]`)?.getBoundingClientRect();
      where = r ? { x: r.left + 24, y: r.bottom } : { x: 0, y: 0 };
    }
    this.hooks.onContextMenu(id, where);
  }

  /** Alt+up / down: the selected rows of one arm move one place (one reorder gesture). */
  _nudge(d) {
    const arm = this.rows.find((r) => r.step.step_id === this.primary)?.step.arm;
    if (!arm) return;
    const armIds = this.rows.filter((r) => r.step.arm === arm).map((r) => r.step.step_id);
    const moving = armIds.filter((id) => this.selected.includes(id));
    const rest = armIds.filter((id) => !moving.includes(id));
    const first = armIds.indexOf(moving[0]);
    const at = Math.max(0, Math.min(rest.length, first + d));
    const order = [...rest.slice(0, at), ...moving, ...rest.slice(at)];
    if (order.join() !== armIds.join()) this.hooks.onReorder(arm, order, moving);
  }

  /**
   * Pointer drags on rows: press, move more than DRAG_START_PX, release over another place. The
   * rows carried are the selection when the pressed row is selected, else the pressed row; they
   * land, in their list order, before the row under the pointer (or after the last row of their
   * arm). A press that does not move is a click (pick with its modifiers).
   */
  _dragging() {
    let press = null;
    const rowBoxes = () => [...this.list.querySelectorAll('[role=option]')].map((el) => ({ el, r: el.getBoundingClientRect() }));
    const clearMarks = () => {
      for (const el of this.list.querySelectorAll('.drop-before, .drop-after, .dragged')) el.classList.remove('drop-before', 'drop-after', 'dragged');
    };
    this.list.addEventListener('pointerdown', (e) => {
      const row = e.target.closest('[role=option]');
      if (!row || e.button !== 0) return;
      press = { id: row.dataset.stepId, arm: row.dataset.arm, x: e.clientX, y: e.clientY, mods: { shiftKey: e.shiftKey, ctrlKey: e.ctrlKey, metaKey: e.metaKey }, drag: false, target: null };
      this.list.setPointerCapture(e.pointerId);
      e.preventDefault(); // no text selection while dragging
      row.focus({ preventScroll: true });
    });
    this.list.addEventListener('pointermove', (e) => {
      if (!press) return;
      if (!press.drag && Math.abs(e.clientY - press.y) < DRAG_START_PX) return;
      if (!press.drag) {
        if (this.readOnly) return;
        press.drag = true;
        press.carried = this.selected.includes(press.id) ? this.rows.filter((r) => this.selected.includes(r.step.step_id) && r.step.arm === press.arm).map((r) => r.step.step_id) : [press.id];
        this.list.classList.add('reordering');
      }
      clearMarks();
      // near the top or bottom edge of the scrolled box: scroll it, so a long list can be crossed
      const box = this.container.getBoundingClientRect();
      if (e.clientY < box.top + EDGE_PX) this.container.scrollTop -= EDGE_PX;
      else if (e.clientY > box.bottom - EDGE_PX) this.container.scrollTop += EDGE_PX;
      const rows = rowBoxes().filter(({ el }) => el.dataset.arm === press.arm);
      for (const { el } of rows) if (press.carried.includes(el.dataset.stepId)) el.classList.add('dragged');
      let target = null; // the row the carried rows go before; null: after the arm's last row
      for (const { el, r } of rows) {
        if (e.clientY < r.top + r.height / 2) {
          target = el.dataset.stepId;
          el.classList.add('drop-before');
          break;
        }
      }
      if (target === null && rows.length) rows.at(-1).el.classList.add('drop-after');
      press.target = target;
    });
    const end = (e, cancelled) => {
      if (!press) return;
      const p = press;
      press = null;
      clearMarks();
      this.list.classList.remove('reordering');
      if (this.list.hasPointerCapture?.(e.pointerId)) this.list.releasePointerCapture(e.pointerId);
      if (cancelled) return;
      if (!p.drag) {
        this.pick(p.id, p.mods);
        return;
      }
      const armIds = this.rows.filter((r) => r.step.arm === p.arm).map((r) => r.step.step_id);
      const rest = armIds.filter((id) => !p.carried.includes(id));
      let at = p.target === null ? rest.length : rest.indexOf(p.target);
      if (at < 0) {
        // dropped before a carried row: land where the first carried row after it would be
        const after = armIds.slice(armIds.indexOf(p.target)).find((id) => !p.carried.includes(id));
        at = after ? rest.indexOf(after) : rest.length;
      }
      const order = [...rest.slice(0, at), ...p.carried, ...rest.slice(at)];
      if (order.join() !== armIds.join()) this.hooks.onReorder(p.arm, order, p.carried);
    };
    this.list.addEventListener('pointerup', (e) => end(e, false));
    this.list.addEventListener('pointercancel', (e) => end(e, true));
    this.list.addEventListener('keydown', (e) => {
      if (e.key === 'Escape' && press) {
        press = null;
        clearMarks();
        this.list.classList.remove('reordering');
      }
    });
  }
}
