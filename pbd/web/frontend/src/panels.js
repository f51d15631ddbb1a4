// The page's HTML parts, built with DOM calls (the server's CSP allows no inline script or
// style): the progress panel (three groups of five task buttons, instructions, the unreachable
// count, the reminder, confidence and submit, skip), the step list, the visibility toggles, the
// questionnaire and the done page. Each render function owns one container and is re-run with
// new state; none talks to the server (main.js does).

import { shortReason, stepKey } from './markers.js';

/** document.createElement with attributes (on* as listeners) and children. */
export function h(tag, attrs = {}, ...children) {
  const el = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (v === null || v === undefined || v === false) continue;
    if (k.startsWith('on') && typeof v === 'function') el.addEventListener(k.slice(2).toLowerCase(), v);
    else if (k === 'class') el.className = v;
    else if (k === 'dataset') Object.assign(el.dataset, v);
    else if (v === true) el.setAttribute(k, '');
    else el.setAttribute(k, String(v));
  }
  for (const c of children.flat()) if (c !== null && c !== undefined && c !== false) el.append(c instanceof Node ? c : String(c));
  return el;
}

export function replace(container, ...children) {
  container.replaceChildren(...children.flat().filter(Boolean));
}

/**
 * Three groups of five buttons, one group per action and one button per task: green check when
 * every pose is reachable (or the task was submitted), the current one darker.
 */
export function renderProgress(container, tasks, currentId, onPick) {
  const byAction = new Map();
  for (const t of tasks) {
    if (!byAction.has(t.action)) byAction.set(t.action, []);
    byAction.get(t.action).push(t);
  }
  const groups = [...byAction.entries()].sort((a, b) => a[0] - b[0]).map(([action, list]) =>
    h(
      'div',
      { class: 'task-group', role: 'group', 'aria-label': `action ${action}` },
      h('span', { class: 'task-group-label' }, `Action ${action}`),
      list
        .sort((a, b) => a.index - b.index)
        .map((t) => {
          const ok = t.unreachable === 0;
          const cls = ['task-button', t.task_id === currentId && 'current', ok && 'all-reachable', t.status !== 'open' && t.status].filter(Boolean).join(' ');
          const status = t.status === 'open' ? (ok ? 'all poses reachable' : `${t.unreachable} unreachable`) : t.status;
          return h(
            'button',
            { type: 'button', class: cls, dataset: { taskId: t.task_id }, 'aria-pressed': t.task_id === currentId ? 'true' : 'false', title: `action ${action}, task ${t.index}: ${status}`, onclick: () => onPick(t.task_id) },
            String(t.index),
            ok ? h('span', { class: 'check', 'aria-hidden': 'true' }, '\u2713') : null,
          );
        }),
    ),
  );
  replace(container, groups);
}

/** The count of unreachable poses, red when non-zero. */
export function renderUnreachable(container, n) {
  container.classList.add('unreachable-count');
  container.classList.toggle('nonzero', n > 0);
  container.textContent = n === 0 ? 'All poses are reachable.' : `${n} pose${n === 1 ? ' is' : 's are'} unreachable.`;
  container.dataset.count = String(n);
}

/**
 * The step list: every step by arm and number, its reachability and the engine's reason; a
 * listbox the keyboard drives (up / down select, Enter or F focuses the view on the step).
 */
export function renderStepList(container, markers, selectedId, { onSelect, onFocus }) {
  const items = [];
  for (const arm of ['right', 'left']) {
    const steps = [...markers.byId.values()].filter((m) => m.step.arm === arm).sort((a, b) => a.step.index - b.step.index);
    if (!steps.length) continue;
    items.push(h('li', { class: 'step-arm', role: 'presentation' }, `${arm} arm`));
    for (const m of steps) {
      const id = m.step.step_id;
      const key = stepKey(m.step);
      const swatch = h('span', { class: `swatch ${m.reachable ? '' : 'grey'}`, 'aria-hidden': 'true' });
      if (m.reachable) swatch.style.backgroundColor = `#${m.ramp.toString(16).padStart(6, '0')}`; // CSSOM: allowed by the CSP
      items.push(
        h(
          'li',
          {
            role: 'option',
            id: `step-${id}`,
            tabindex: id === selectedId ? '0' : '-1',
            class: `step-item ${m.reachable ? 'reachable' : 'unreachable'} ${id === selectedId ? 'selected' : ''} ${m.group.visible ? '' : 'hidden-in-view'}`,
            'aria-selected': id === selectedId ? 'true' : 'false',
            dataset: { step: key, stepId: id },
            onclick: () => onSelect(id, true),
          },
          swatch,
          h('span', { class: 'step-name' }, `${arm} ${m.step.index + 1}`),
          h('span', { class: 'step-gripper' }, m.step.gripper === 'closed' ? 'closed' : 'open'),
          h('span', { class: 'step-state' }, m.reachable ? 'reachable' : reasonText(m)),
        ),
      );
    }
  }
  const list = h('ul', { class: 'step-list', role: 'listbox', 'aria-label': 'steps' }, items);
  list.addEventListener('keydown', (e) => {
    const options = [...list.querySelectorAll('[role=option]')];
    const k = options.findIndex((o) => o.dataset.stepId === selectedId);
    if (e.key === 'ArrowDown' || e.key === 'ArrowUp') {
      e.preventDefault();
      const next = options[Math.min(options.length - 1, Math.max(0, k + (e.key === 'ArrowDown' ? 1 : -1)))];
      if (next) onSelect(next.dataset.stepId, false);
    } else if ((e.key === 'Enter' || e.key === ' ') && k >= 0) {
      e.preventDefault();
      onFocus(options[k].dataset.stepId);
    }
  });
  replace(container, list);
  const current = list.querySelector('.selected');
  if (current) current.scrollIntoView({ block: 'nearest' });
  if (current && container.contains(document.activeElement)) current.focus();
  else if (!current) list.querySelector('[role=option]')?.setAttribute('tabindex', '0');
  return list;
}

function reasonText(m) {
  const r = m.fullReason;
  return r?.text || shortReason(r);
}

/** The confidence question: the study's scale (ordinal choices or a percent); returns a getter. */
export function renderConfidence(container, spec, onChange) {
  let value = null;
  if (spec?.scale === 'percent') {
    const out = h('output', { class: 'percent-value' }, 'not set');
    const input = h('input', { type: 'range', min: spec.min ?? 0, max: spec.max ?? 100, step: 5, value: 50, name: 'confidence', 'aria-label': 'confidence in percent' });
    input.addEventListener('input', () => {
      value = Number(input.value);
      out.textContent = `${value}%`;
      onChange(value);
    });
    replace(container, h('label', { class: 'confidence-percent' }, 'How sure are you that the robot will succeed?', input, out));
  } else {
    const choices = spec?.choices ?? [
      { value: 2, label: 'succeed' },
      { value: 1, label: 'maybe' },
      { value: 0, label: 'fail' },
    ];
    const radios = choices.map((c) =>
      h(
        'label',
        { class: 'choice' },
        h('input', { type: 'radio', name: 'confidence', value: c.value, dataset: { label: c.label }, onchange: () => { value = c.value; onChange(value); } }),
        ` ${c.label}`,
      ),
    );
    replace(container, h('fieldset', { class: 'confidence' }, h('legend', {}, 'Will the robot succeed with your fix?'), radios));
  }
  return () => value;
}

/** NASA-TLX scales, Likert items and free text from GET /api/w/questionnaire. */
export function renderQuestionnaire(container, items, onSubmit) {
  const answers = {};
  const touched = new Set();
  const status = h('p', { class: 'status', role: 'status' });
  const required = items.filter((i) => i.kind !== 'text').map((i) => i.key);
  const fields = items.map((item) => {
    const [low, high] = item.anchors ?? ['', ''];
    if (item.kind === 'text') {
      const ta = h('textarea', { name: item.key, rows: 4, 'aria-label': item.label });
      ta.addEventListener('input', () => {
        answers[item.key] = ta.value;
      });
      return h('label', { class: 'q-item q-text', dataset: { key: item.key } }, h('span', { class: 'q-label' }, item.label), ta);
    }
    if (item.kind === 'tlx') {
      const input = h('input', { type: 'range', name: item.key, min: item.min, max: item.max, step: item.step ?? 5, value: Math.round((item.min + item.max) / 2), 'aria-label': item.label });
      const out = h('output', { class: 'q-value' }, '\u2013');
      input.addEventListener('input', () => {
        answers[item.key] = Number(input.value);
        touched.add(item.key);
        out.textContent = input.value;
        wrap.classList.add('answered');
      });
      const wrap = h('div', { class: 'q-item q-tlx', dataset: { key: item.key } }, h('span', { class: 'q-label' }, item.label), h('div', { class: 'q-scale' }, h('span', { class: 'anchor' }, low), input, h('span', { class: 'anchor' }, high)), out);
      return wrap;
    }
    const radios = [];
    for (let v = item.min; v <= item.max; v++) {
      radios.push(
        h('label', { class: 'likert-choice' }, h('input', { type: 'radio', name: item.key, value: v, 'aria-label': `${item.label}: ${v}`, onchange: () => { answers[item.key] = v; touched.add(item.key); wrap.classList.add('answered'); } }), h('span', {}, String(v))),
      );
    }
    const wrap = h('fieldset', { class: 'q-item q-likert', dataset: { key: item.key } }, h('legend', { class: 'q-label' }, item.label), h('div', { class: 'q-scale' }, h('span', { class: 'anchor' }, low), radios, h('span', { class: 'anchor' }, high)));
    return wrap;
  });
  const button = h('button', { type: 'submit', class: 'primary', id: 'questionnaire-submit' }, 'Send answers');
  const form = h('form', { class: 'questionnaire', novalidate: true }, fields, button, status);
  form.addEventListener('submit', async (e) => {
    e.preventDefault();
    const missing = required.filter((k) => !touched.has(k));
    for (const el of form.querySelectorAll('.q-item')) el.classList.toggle('missing', missing.includes(el.dataset.key));
    if (missing.length) {
      status.textContent = `Please answer every item (${missing.length} left).`;
      form.querySelector('.missing')?.scrollIntoView({ block: 'center' });
      return;
    }
    button.disabled = true;
    status.textContent = 'Sending\u2026';
    try {
      await onSubmit({ ...answers });
    } catch (err) {
      status.textContent = `Not sent: ${err.message}${err.field ? ` (${err.field})` : ''}`;
      button.disabled = false;
    }
  });
  replace(container, form);
}

/** The completion: a code, Prolific's completion URL, or MTurk's externalSubmit form. */
export function renderDone(container, completion) {
  if (!completion) {
    replace(container, h('p', {}, 'Thank you. Your answers are saved.'));
    return;
  }
  const parts = [h('h2', {}, 'Thank you!'), h('p', {}, 'Your completion code:'), h('p', { class: 'completion-code', id: 'completion-code' }, completion.code)];
  if (completion.kind === 'prolific' && completion.url) {
    parts.push(h('p', {}, h('a', { class: 'button primary', id: 'completion-link', href: completion.url, target: '_top' }, 'Return to Prolific')));
  } else if (completion.kind === 'mturk' && completion.url) {
    const fields = Object.entries(completion.fields ?? {}).map(([k, v]) => h('input', { type: 'hidden', name: k, value: v }));
    parts.push(h('form', { method: 'POST', action: completion.url, target: '_top', id: 'mturk-submit' }, fields, h('button', { type: 'submit', class: 'primary' }, 'Submit the HIT')));
  } else {
    parts.push(h('p', {}, 'Paste this code where your study asks for it.'));
  }
  replace(container, parts);
}
