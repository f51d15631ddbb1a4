// The editor's right-click menu (the adaptation paper's Fig. 2a: "the reference frame of a pose
// can be changed by right clicking on its visualization; a menu appears with possible frame
// options and the current reference frame is denoted by an x"), opened on a step's marker in
// the 3D view or on its row, or from the keyboard (the ContextMenu key or Shift+F10 on a row).
// A WAI-ARIA menu: Up / Down (wrapping), Home / End, Enter or Space picks, Escape or Tab or a
// press outside dismisses it and gives the focus back. Keys pressed in it go no further (the
// page's single-key shortcuts do not fire behind it).

import { h } from './panels.js';

export class ContextMenu {
  constructor() {
    this.el = null;
    this.onClose = null;
    this._outside = (e) => {
      if (this.el && !this.el.contains(e.target)) this.close();
    };
    this._away = () => this.close();
  }

  get isOpen() {
    return this.el !== null;
  }

  /**
   * @param {{x: number, y: number, label: string, items: Array<object>, onClose?: Function}} spec
   *   items: {heading} | {separator: true} | {label, checked?: boolean (a frame choice: drawn
   *   with an x when true), disabled?, hint?, id?, onSelect}. Focus goes to the checked item, else
   *   the first enabled one.
   */
  open({ x, y, label, items, onClose }) {
    this.close();
    this.onClose = onClose ?? null;
    const entries = items.map((it) => {
      if (it.separator) return h('div', { class: 'menu-sep', role: 'separator' });
      if (it.heading) return h('div', { class: 'menu-heading', role: 'presentation' }, it.heading);
      const radio = it.checked !== undefined;
      const el = h(
        'div',
        {
          role: radio ? 'menuitemradio' : 'menuitem',
          class: ['menu-item', it.checked && 'checked', it.disabled && 'disabled'].filter(Boolean).join(' '),
          tabindex: '-1',
          id: it.id,
          title: it.hint,
          ...(radio ? { 'aria-checked': it.checked ? 'true' : 'false' } : {}),
          ...(it.disabled ? { 'aria-disabled': 'true' } : {}),
        },
        h('span', { class: 'menu-mark', 'aria-hidden': 'true' }, it.checked ? '\u00d7' : ''),
        h('span', { class: 'menu-label' }, it.label),
      );
      el.addEventListener('click', (e) => {
        e.stopPropagation();
        if (!it.disabled) this._pick(it);
      });
      el.addEventListener('pointermove', () => el.focus({ preventScroll: true }));
      return el;
    });
    this.el = h('div', { class: 'context-menu', id: 'context-menu', role: 'menu', 'aria-label': label, tabindex: '-1' }, entries);
    this.el.addEventListener('keydown', (e) => this._key(e));
    this.el.addEventListener('contextmenu', (e) => e.preventDefault());
    document.body.append(this.el);
    // inside the window, where it was asked for (flipped up / left near the edges)
    const r = this.el.getBoundingClientRect();
    const left = x + r.width > window.innerWidth - 4 ? Math.max(4, x - r.width) : x;
    const top = y + r.height > window.innerHeight - 4 ? Math.max(4, y - r.height) : y;
    this.el.style.left = `${Math.round(left)}px`;
    this.el.style.top = `${Math.round(top)}px`;
    const focusable = this._items();
    (focusable.find((el) => el.classList.contains('checked')) ?? focusable[0] ?? this.el).focus({ preventScroll: true });
    document.addEventListener('pointerdown', this._outside, true);
    window.addEventListener('blur', this._away);
    window.addEventListener('resize', this._away);
  }

  close({ restoreFocus = true } = {}) {
    if (!this.el) return;
    const el = this.el;
    this.el = null;
    el.remove();
    document.removeEventListener('pointerdown', this._outside, true);
    window.removeEventListener('blur', this._away);
    window.removeEventListener('resize', this._away);
    const done = this.onClose;
    this.onClose = null;
    if (restoreFocus) done?.();
  }

  _items() {
    return [...this.el.querySelectorAll('[role^=menuitem]:not(.disabled)')];
  }

  _pick(item) {
    this.close();
    item.onSelect?.();
  }

  _key(e) {
    e.stopPropagation(); // the page's shortcuts (g, Delete, Escape...) are not for behind the menu
    const items = this._items();
    const k = items.indexOf(document.activeElement);
    const go = (i) => items.length && items[(i + items.length) % items.length].focus({ preventScroll: true });
    if (e.key === 'ArrowDown') go(k + 1);
    else if (e.key === 'ArrowUp') go(k < 0 ? -1 : k - 1);
    else if (e.key === 'Home') go(0);
    else if (e.key === 'End') go(-1);
    else if (e.key === 'Escape' || e.key === 'Tab') this.close();
    else if (e.key === 'Enter' || e.key === ' ') {
      if (k >= 0) document.activeElement.click();
    } else return;
    e.preventDefault();
  }
}
