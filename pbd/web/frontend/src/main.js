// The worker's single-page app: session -> instructions -> tasks -> questionnaire -> done, each
// phase as the server's session says (so a returning worker resumes where they were). The task
// page: the 3D view on the left, the progress panel on the right; edits go to the server as the
// worker drags (throttled) and at every drag end, one request at a time, each with the version
// the page last saw.

import * as api from './api.js';
import { Instructions } from './instructions.js';
import { Markers, stepKey } from './markers.js';
import { renderConfidence, renderDone, renderProgress, renderQuestionnaire, renderStepList, renderUnreachable } from './panels.js';
import { View } from './scene.js';
import { DRAG_SEND_INTERVAL_MS } from './style.js';

const $ = (id) => document.getElementById(id);
const pages = ['instructions', 'tasks', 'questionnaire', 'done'];

function countBy(items, key) {
  const out = new Map();
  for (const x of items) out.set(key(x), (out.get(key(x)) ?? 0) + 1);
  return out;
}

function showPage(name) {
  for (const p of pages) $(`page-${p}`).hidden = p !== name;
  document.body.dataset.phase = name;
}

function fatal(message) {
  const box = $('fatal');
  box.textContent = message;
  box.hidden = false;
}

class TaskPage {
  constructor(app) {
    this.app = app;
    this.task = null;
    this.queue = []; // edits waiting: {stepId, pose, final}; at most one non-final per step
    this.inflight = false;
    this.lastSent = 0;
    this.gesture = null;
    this.view = new View($('view'));
    this.markers = new Markers(this.view, {
      onSelect: (id) => this.selected(id),
      onDragStart: () => {
        this.gesture = api.uuid(); // one gesture per drag: undo takes back the whole drag
      },
      onDragMove: (id, pose) => this.dragMove(id, pose),
      onDragEnd: (id, pose) => this.enqueue({ stepId: id, pose, final: true, gesture: this.gesture }),
    });
    this.getConfidence = () => null;
    this.wire();
  }

  wire() {
    $('undo').addEventListener('click', () => this.undoRedo('undo'));
    $('redo').addEventListener('click', () => this.undoRedo('redo'));
    $('submit').addEventListener('click', () => this.submit());
    $('skip').addEventListener('click', () => this.skip());
    $('focus').addEventListener('click', () => this.markers.focusSelected());
    $('reset-view').addEventListener('click', () => this.view.resetCamera());
    for (const id of ['only-unreachable', 'only-neighbours', 'arm-filter']) $(id).addEventListener('change', () => this.applyFilter());
    document.addEventListener('keydown', (e) => this.key(e));
  }

  key(e) {
    if (document.body.dataset.phase !== 'tasks') return;
    const inField = e.target.closest?.('input, textarea, select');
    const mod = e.ctrlKey || e.metaKey;
    if (mod && !e.altKey && e.key.toLowerCase() === 'z') {
      e.preventDefault();
      this.undoRedo(e.shiftKey ? 'redo' : 'undo');
    } else if (mod && e.key.toLowerCase() === 'y') {
      e.preventDefault();
      this.undoRedo('redo');
    } else if (inField) {
      // typing in a field: no single-key shortcuts
    } else if (e.key === 'Escape') {
      this.markers.select(null);
    } else if (e.key === 'f' || e.key === 'F') {
      this.markers.focusSelected();
    } else if (e.key === 'n' || e.key === 'p') {
      this.step(e.key === 'n' ? 1 : -1);
    }
  }

  step(d) {
    const ids = [...$('steps').querySelectorAll('[role=option]')].map((o) => o.dataset.stepId);
    const k = ids.indexOf(this.markers.selected);
    const next = ids[Math.min(ids.length - 1, Math.max(0, k + d))];
    if (next) this.selectFromList(next, true);
  }

  async open(taskId) {
    await this.flush();
    this.setStatus('Loading the task\u2026');
    const task = await api.getTask(taskId);
    this.task = task;
    const readOnly = this.app.session.preview || task.status !== 'open';
    await this.view.setScene(task.scene);
    this.markers.setTask(task);
    this.markers.setEditable(!readOnly);
    this.view.resetCamera();
    this.getConfidence = renderConfidence($('confidence'), this.app.session.confidence, () => this.refreshButtons());
    document.body.classList.toggle('read-only', readOnly);
    const ofAction = this.app.session.tasks.filter((t) => t.action === task.action).length;
    $('task-title').textContent = `Action ${task.action}, arrangement ${task.index} of ${ofAction}`;
    this.refresh();
    this.setStatus(readOnly ? (this.app.session.preview ? 'Preview: accept the HIT to work on it.' : `This task is ${task.status}.`) : 'Select a grey pose, then drag its arrows or rings.');
  }

  refresh() {
    const t = this.task;
    const s = this.app.session;
    const entry = s.tasks.find((x) => x.task_id === t.task_id);
    if (entry) entry.unreachable = t.unreachable;
    renderProgress($('progress'), s.tasks, t.task_id, (id) => this.pick(id));
    renderUnreachable($('unreachable'), t.unreachable);
    this.renderSteps();
    this.refreshButtons();
  }

  renderSteps() {
    renderStepList($('steps'), this.markers, this.markers.selected, {
      onSelect: (id, focus) => this.selectFromList(id, focus),
      onFocus: (id) => this.selectFromList(id, true),
    });
  }

  refreshButtons() {
    const open = this.task && this.task.status === 'open' && !this.app.session.preview;
    const busy = this.inflight || this.queue.length > 0;
    $('undo').disabled = !open || busy || !this.task.can_undo;
    $('redo').disabled = !open || busy || !this.task.can_redo;
    $('submit').disabled = !open || busy || this.getConfidence() === null;
    $('skip').disabled = !open || busy;
  }

  async pick(taskId) {
    if (taskId === this.task?.task_id) return;
    try {
      await this.open(taskId);
    } catch (err) {
      this.setStatus(`Could not open the task: ${err.message}`, true);
    }
  }

  selectFromList(id, focus) {
    this.markers.select(id);
    if (focus) this.markers.focusSelected();
    $('steps').querySelector(`[data-step-id="${CSS.escape(id)}"]`)?.focus();
  }

  selected(id) {
    this.renderSteps();
    const m = id && this.markers.byId.get(id);
    if (!m) {
      $('selection').textContent = 'No pose selected.';
      return;
    }
    const state = m.reachable ? 'reachable' : `unreachable: ${m.fullReason?.text ?? 'out of reach'}`;
    $('selection').textContent = `Selected ${m.step.arm} ${m.step.index + 1} (${state}).`;
    this.applyFilter();
  }

  applyFilter() {
    const onlyUnreachable = $('only-unreachable').checked;
    const onlyNeighbours = $('only-neighbours').checked;
    const arm = $('arm-filter').value;
    const near = onlyNeighbours && this.markers.selected ? this.markers.neighbours(this.markers.selected) : null;
    this.markers.setFilter((m) => (!onlyUnreachable || !m.reachable) && (arm === 'both' || m.step.arm === arm) && (!near || near.has(m.step.step_id)));
    this.renderSteps();
  }

  dragMove(stepId, pose) {
    const now = performance.now();
    if (now - this.lastSent < DRAG_SEND_INTERVAL_MS) return;
    this.lastSent = now;
    this.enqueue({ stepId, pose, final: false, gesture: this.gesture });
  }

  enqueue(edit) {
    // a newer pose of the same step replaces a mid-drag one that has not left yet
    this.queue = this.queue.filter((q) => q.final || q.stepId !== edit.stepId);
    this.queue.push(edit);
    if (edit.final) this.setStatus('Saving\u2026');
    this.pump();
  }

  async pump() {
    if (this.inflight || !this.queue.length) return this.refreshButtons();
    const edit = this.queue.shift();
    this.inflight = true;
    this.refreshButtons();
    try {
      const task = await api.postEdit(this.task.task_id, {
        expectedVersion: this.task.version,
        stepId: edit.stepId,
        poseBase: edit.pose,
        workerClockMs: Date.now(), // the worker's clock, epoch [ms]
        final: edit.final,
        gestureId: edit.gesture,
      });
      this.apply(task);
      if (edit.final && !this.queue.length) this.setStatus(this.savedText());
    } catch (err) {
      this.failed(err);
    } finally {
      this.inflight = false;
      this.pump();
    }
  }

  /** Resolves once every queued edit has had its answer. */
  flush() {
    return new Promise((resolve) => {
      const wait = () => (this.inflight || this.queue.length ? setTimeout(wait, 20) : resolve());
      wait();
    });
  }

  apply(task) {
    this.task = task;
    this.markers.update(task);
    this.refresh();
    const id = this.markers.selected;
    if (id) this.selected(id);
  }

  savedText() {
    const n = this.task.unreachable;
    return n ? `Saved. ${n} pose${n === 1 ? '' : 's'} still unreachable.` : 'Saved. Every pose is reachable now.';
  }

  failed(err) {
    if (err.status === 409 && err.body?.task) {
      this.queue = [];
      this.apply(err.body.task);
      this.setStatus('This task was changed elsewhere (another tab?): showing its current state.', true);
    } else {
      this.setStatus(`Not saved: ${err.message}`, true);
    }
  }

  async undoRedo(which) {
    if (!this.task || $(which).disabled) return;
    await this.flush();
    this.inflight = true;
    this.refreshButtons();
    try {
      const task = await (which === 'undo' ? api.undo : api.redo)(this.task.task_id, this.task.version);
      this.apply(task);
      this.setStatus(which === 'undo' ? 'Undone.' : 'Redone.');
    } catch (err) {
      this.failed(err);
    } finally {
      this.inflight = false;
      this.refreshButtons();
    }
  }

  async submit() {
    const confidence = this.getConfidence();
    if (confidence === null || $('submit').disabled) return;
    await this.flush();
    this.setStatus('Submitting\u2026');
    $('submit').disabled = true;
    try {
      const { session } = await api.submitTask(this.task.task_id, confidence);
      await this.app.sessionChanged(session);
    } catch (err) {
      this.setStatus(`Not submitted: ${err.message}`, true);
      this.refreshButtons();
    }
  }

  async skip() {
    if ($('skip').disabled) return;
    await this.flush();
    this.setStatus('Moving on\u2026');
    try {
      const { session } = await api.skipTask(this.task.task_id, 'cannot be fixed');
      await this.app.sessionChanged(session);
    } catch (err) {
      this.setStatus(`Not skipped: ${err.message}`, true);
    }
  }

  setStatus(text, error = false) {
    const el = $('status');
    el.textContent = text;
    el.classList.toggle('error', error);
  }
}

class App {
  async start() {
    try {
      this.session = await api.getSession();
    } catch (err) {
      fatal(err.status === 401 ? 'Your session was not found: open your study link again.' : `The study could not be loaded: ${err.message}`);
      return;
    }
    if (this.session.preview) {
      $('banner').textContent = 'Preview: accept the HIT to work on it. Nothing you do here is saved.';
      $('banner').hidden = false;
    }
    await this.route();
  }

  async sessionChanged(session) {
    this.session = session;
    await this.route();
  }

  async route() {
    const phase = this.session.phase;
    if (phase === 'instructions') return this.instructions();
    if (phase === 'tasks') return this.tasks();
    if (phase === 'questionnaire') return this.questionnaire();
    return this.done();
  }

  async instructions() {
    showPage('instructions');
    const data = await api.getInstructions();
    this.intro = new Instructions($('instructions'), data, {
      preview: this.session.preview,
      tasksPerAction: Math.max(1, ...countBy(this.session.tasks, (t) => t.action).values()),
      onDone: async () => {
        await api.markInstructionsViewed();
        this.session = await api.getSession();
        this.intro.dispose();
        this.intro = null;
        await this.route();
      },
    });
  }

  async tasks() {
    showPage('tasks');
    this.page ??= new TaskPage(this);
    const open = this.session.tasks.filter((t) => t.status === 'open').sort((a, b) => a.action - b.action || a.index - b.index);
    const next = open[0] ?? this.session.tasks[0];
    if (next) await this.page.open(next.task_id);
    else this.page.setStatus('No tasks in this session.', true);
  }

  async questionnaire() {
    showPage('questionnaire');
    const { items } = await api.getQuestionnaire();
    renderQuestionnaire($('questionnaire'), items, async (answers) => {
      const { session } = await api.postQuestionnaire(answers);
      await this.sessionChanged(session);
    });
  }

  done() {
    showPage('done');
    renderDone($('done'), this.session.completion);
  }
}

const app = new App();

/** Test hooks for the browser tests (read-only views of the page's state, plus projections). */
window.__pbd = {
  app,
  gizmoHandleScreen: (axis, mode = 'translate', delta = 0) => app.page?.markers.gizmoHandleScreen(axis, mode, delta) ?? null,
  selectedStep: () => {
    const m = app.page?.markers.selected && app.page.markers.byId.get(app.page.markers.selected);
    return m ? { step_id: m.step.step_id, key: stepKey(m.step), reachable: m.reachable, pose_base: app.page.markers.eePose(m.step.step_id) } : null;
  },
  stepScreen: (stepId) => {
    const m = app.page?.markers.byId.get(stepId);
    return m ? app.page.view.toClient(m.group.position) : null;
  },
  idle: () => Boolean(app.page) && !app.page.inflight && app.page.queue.length === 0,
  frames: () => app.page?.view.frames ?? 0,
  visibleSteps: () => [...(app.page?.markers.byId.values() ?? [])].filter((m) => m.group.visible).map((m) => stepKey(m.step)),
  /** Every marker as drawn: its colour, reachability and the reason tag it carries (or null). */
  markers: () => [...(app.page?.markers.byId.values() ?? [])].map((m) => ({ key: stepKey(m.step), step_id: m.step.step_id, reachable: m.reachable, colour: m.material.color.getHex(), tag: m.reasonTag ? m.reason : null })),
  task: () => app.page?.task ?? null,
  /** The task page's scene (table, landmarks, robot and its meshes) is drawn. */
  ready: () => Boolean(app.page?.task && app.page.view.ready),
};

app.start().catch((err) => fatal(`Something went wrong: ${err.message}`));
