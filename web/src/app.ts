// gearuq dashboard: submit a job, follow it live, compare the solvers on plots.

import 'uplot/dist/uPlot.min.css';
import './style.css';
import { api, eventsUrl, FieldError, HttpError, Job, Spec, Status } from './api';
import { AuthEventSource, getToken, onAuthProblem, setToken, StreamEvent } from './auth';
import { find, lineOf, locate, parseErrorAt } from './jsonpath';
import { centralRange, massOutside } from './qoi-plot';
import { ResultView } from './result';
import { SweepView } from './sweep';
import { COORDS, duration, el, fmtSeconds, fmtTime } from './units';

const $ = <T extends HTMLElement>(id: string) => document.getElementById(id) as T;

const ACTIVE: Status[] = ['queued', 'running'];
const isActive = (j: Job) => ACTIVE.includes(j.status);

const state = {
  jobs: new Map<string, Job>(),
  order: [] as string[],
  next: null as string | null,
  selected: null as string | null,
  view: null as ResultView | SweepView | null,
  viewFor: null as { id: string; status: Status } | null,
  events: null as AuthEventSource | null,
  eventsFor: null as string | null,
  templates: new Map<string, () => Promise<Spec | string>>(),
};

// ---------------------------------------------------------------- editor and submit

const editor = $<HTMLTextAreaElement>('spec');
const gutter = $<HTMLPreElement>('gutter');
const errorsBox = $<HTMLDivElement>('spec-errors');
const submitBtn = $<HTMLButtonElement>('submit');
let errorLines = new Set<number>();

function renderGutter() {
  const n = editor.value.split('\n').length;
  const lines: string[] = [];
  for (let i = 1; i <= n; i++) lines.push(errorLines.has(i) ? `<b>${i}</b>` : String(i));
  gutter.innerHTML = lines.join('\n') + '\n';
  gutter.scrollTop = editor.scrollTop;
}

function setEditor(spec: Spec | string) {
  editor.value = typeof spec === 'string' ? spec : JSON.stringify(spec, null, 2);
  clearErrors();
  editor.scrollTop = 0;
}

function clearErrors() {
  errorLines = new Set();
  errorsBox.hidden = true;
  errorsBox.replaceChildren();
  $('editor-wrap').classList.remove('invalid');
  renderGutter();
}

function select(start: number, end: number) {
  editor.focus();
  editor.setSelectionRange(start, end);
  const line = lineOf(editor.value, start);
  const lh = parseFloat(getComputedStyle(editor).lineHeight) || 18;
  editor.scrollTop = Math.max(0, (line - 4) * lh);
}

function showErrors(title: string, errors: FieldError[], detail?: string) {
  const text = editor.value;
  const spans = locate(text);
  errorLines = new Set();
  const items = errors.map((e) => {
    const span = find(spans, e.path);
    const line = span ? lineOf(text, span.start) : null;
    if (line) errorLines.add(line);
    const li = el(
      'li',
      { 'data-path': e.path, title: span ? 'show in the editor' : undefined },
      el('code', { class: 'path' }, e.path || '(whole spec)'),
      el('span', { class: 'msg' }, e.message),
      line ? el('span', { class: 'line' }, `line ${line}`) : null,
    );
    if (span) li.addEventListener('click', () => select(span.start, span.end));
    return li;
  });
  errorsBox.replaceChildren(
    ...[
      el('div', { class: 'errors-title' }, title),
      detail ? el('p', { class: 'errors-detail' }, detail) : null,
      items.length ? el('ul', {}, ...items) : null,
    ].filter((x): x is NonNullable<typeof x> => x !== null),
  );
  errorsBox.hidden = false;
  const hint = $('spec-hint');
  hint.textContent = 'JSON job spec · Ctrl+Enter submits';
  hint.classList.remove('ok');
  $('editor-wrap').classList.add('invalid');
  renderGutter();
}

async function submit() {
  const body = editor.value;
  try {
    JSON.parse(body);
  } catch (e) {
    const at = parseErrorAt(body, e);
    showErrors('This is not valid JSON', [{ path: '', message: `${(e as Error).message}${at ? ` (line ${at.line}, column ${at.col})` : ''}` }]);
    if (at) errorLines.add(at.line), renderGutter();
    return;
  }
  submitBtn.disabled = true;
  submitBtn.textContent = 'Submitting…';
  try {
    const job = await api.submit(body);
    clearErrors();
    upsert(job, true);
    renderJobs();
    openJob(job.id);
    schedulePoll();
    flash(`Queued job ${job.spec?.name ?? job.id}`);
  } catch (e) {
    if (e instanceof HttpError) {
      const p = e.problem;
      const n = p.errors?.length ?? 0;
      const title = n
        ? `The service refused this spec: ${n} problem${n === 1 ? '' : 's'}`
        : `The service refused this spec (${p.status ?? e.status} ${p.title ?? ''})`;
      showErrors(title, p.errors ?? [], n ? undefined : p.detail);
    } else {
      showErrors('Could not reach the service', [], (e as Error).message);
    }
  } finally {
    submitBtn.disabled = false;
    submitBtn.textContent = 'Submit job';
  }
}

let flashTimer = 0;
function flash(text: string) {
  const hint = $('spec-hint');
  hint.textContent = text;
  hint.classList.add('ok');
  clearTimeout(flashTimer);
  flashTimer = window.setTimeout(() => {
    hint.textContent = 'JSON job spec · Ctrl+Enter submits';
    hint.classList.remove('ok');
  }, 4000);
}

async function presetSpec(): Promise<Spec> {
  const base: Spec = {
    name: 'guerine2015 preset, every value spelled out',
    preset: 'guerine2015',
  };
  try {
    const p = await api.preset('guerine2015');
    const model = (p.model && typeof p.model === 'object' ? p.model : null) as Record<string, unknown> | null;
    const time = (p.time && typeof p.time === 'object' ? p.time : null) as Record<string, unknown> | null;
    if (model) base.model = model;
    if (time) base.time = time;
  } catch {
    /* the bare preset name is still a valid spec */
  }
  return {
    ...base,
    uncertain: [{ parameter: 'wheel_radius', distribution: { kind: 'normal', mean: 1.0, std: 0.02 } }],
    solvers: [
      { method: 'pc', order: 8 },
      { method: 'collocation', nodes: 32 },
      { method: 'mc', samples: 10000, seed: 1 },
    ],
    outputs: [...COORDS],
  };
}

async function initTemplates() {
  const sel = $<HTMLSelectElement>('template');
  let examples: { name: string; text: string; spec: Spec }[] = [];
  try {
    examples = (await api.examples()).examples.flatMap((ex) => {
      try {
        return [{ ...ex, spec: JSON.parse(ex.text) as Spec }];
      } catch {
        return [];
      }
    });
  } catch {
    /* only the preset then */
  }
  for (const ex of examples) state.templates.set(`example:${ex.name}`, async () => ex.text);
  state.templates.set('preset', presetSpec);
  sel.replaceChildren(
    el(
      'optgroup',
      { label: 'examples/' },
      ...examples.map((ex) => el('option', { value: `example:${ex.name}` }, `${ex.name}.json — ${ex.spec.name ?? ''}`)),
    ),
    el('optgroup', { label: 'preset' }, el('option', { value: 'preset' }, 'guerine2015 — every preset value, editable')),
  );
  const first = examples.find((e) => e.name === 'quick') ? 'example:quick' : sel.options[0]?.value;
  if (first) {
    sel.value = first;
    setEditor(await state.templates.get(first)!());
  }
  sel.addEventListener('change', async () => {
    const make = state.templates.get(sel.value);
    if (make) setEditor(await make());
  });
}

// ---------------------------------------------------------------- jobs list

function upsert(job: Job, front = false) {
  const old = state.jobs.get(job.id);
  state.jobs.set(job.id, { ...old, ...job, spec: job.spec ?? old?.spec });
  if (!state.order.includes(job.id)) {
    if (front) state.order.unshift(job.id);
    else state.order.push(job.id);
  }
}

function jobName(j: Job) {
  return j.name || j.spec?.name || `job ${j.id.slice(0, 8)}`;
}

function summary(j: Job) {
  const s = j.spec;
  if (!s) return '';
  const solvers = (s.solvers ?? []).map((x) => x.label ?? `${x.method}-${x.order ?? x.samples ?? x.nodes ?? ''}`);
  return solvers.join(' · ');
}

function progressBar(j: Job, big = false) {
  const pct = Math.round(Math.max(0, Math.min(1, j.progress ?? 0)) * 100);
  const shown = j.status === 'succeeded' || j.status === 'failed' ? 100 : pct;
  return el(
    'div',
    { class: `progress ${j.status}${big ? ' big' : ''}`, role: 'progressbar', 'aria-valuemin': 0, 'aria-valuemax': 100, 'aria-valuenow': shown },
    el('div', { class: 'fill', style: `width:${shown}%` }),
    big ? el('span', { class: 'pct' }, `${shown} %`) : null,
  );
}

const badge = (s: Status) => el('span', { class: `badge ${s}`, 'data-testid': 'status' }, s);

function renderJobs() {
  const list = $<HTMLUListElement>('jobs');
  if (!state.order.length) {
    list.replaceChildren(el('li', { class: 'none' }, 'No jobs yet. Submit one above.'));
    return;
  }
  list.replaceChildren(
    ...state.order.map((id) => {
      const j = state.jobs.get(id)!;
      const took = duration(j.started_at, j.finished_at);
      const li = el(
        'li',
        { class: `job${id === state.selected ? ' selected' : ''}`, 'data-id': id, 'data-status': j.status, tabindex: 0 },
        el('div', { class: 'row' }, el('span', { class: 'name', title: jobName(j) }, jobName(j)), badge(j.status)),
        progressBar(j),
        el(
          'div',
          { class: 'row meta' },
          el('span', { class: 'solvers' }, summary(j)),
          el('span', {}, `${fmtTime(j.created_at)}${took !== null && j.started_at ? ` · ${fmtSeconds(took)}` : ''}`),
        ),
      );
      li.addEventListener('click', () => openJob(id));
      li.addEventListener('keydown', (e) => {
        if (e.key === 'Enter') openJob(id);
      });
      return li;
    }),
  );
  $('more').hidden = !state.next;
}

async function refreshJobs() {
  try {
    const { jobs, next } = await api.jobs();
    const fresh = jobs.filter((j) => !state.order.includes(j.id));
    for (const j of jobs) upsert(j);
    // The service lists newest first: keep that order for the jobs it just named.
    if (fresh.length) {
      const named = new Set(jobs.map((j) => j.id));
      state.order = [...jobs.map((j) => j.id), ...state.order.filter((id) => !named.has(id))];
    }
    if (state.next === null || fresh.length) state.next = next;
    $('health').textContent = 'service: up';
    $('health').className = 'health up';
  } catch {
    $('health').textContent = 'service: unreachable';
    $('health').className = 'health down';
  }
  renderJobs();
  const sel = state.selected ? state.jobs.get(state.selected) : null;
  if (sel) renderSelected();
}

async function olderJobs() {
  if (!state.next) return;
  try {
    const { jobs, next } = await api.jobs(state.next);
    for (const j of jobs) upsert(j);
    state.next = next;
  } catch {
    state.next = null;
  }
  renderJobs();
}

let pollTimer = 0;
function schedulePoll() {
  clearTimeout(pollTimer);
  const active = [...state.jobs.values()].some(isActive);
  pollTimer = window.setTimeout(
    async () => {
      await refreshJobs();
      schedulePoll();
    },
    active ? 1500 : 8000,
  );
}

// ---------------------------------------------------------------- the selected job

function follow(id: string | null) {
  if (state.eventsFor === id) return;
  state.events?.close();
  state.events = null;
  state.eventsFor = id;
  if (!id) return;
  const es = new AuthEventSource(eventsUrl(id));
  state.events = es;
  const onEvent = (ev: StreamEvent) => {
    let doc: unknown;
    try {
      doc = JSON.parse(ev.data);
    } catch {
      return;
    }
    if (!doc || typeof doc !== 'object') return;
    const o = doc as Record<string, unknown>;
    const inner = (o.job && typeof o.job === 'object' ? o.job : o) as Partial<Job>;
    const cur = state.jobs.get(id);
    if (!cur) return;
    const patch: Partial<Job> = {};
    if (typeof inner.progress === 'number') patch.progress = inner.progress;
    if (typeof inner.status === 'string') patch.status = inner.status as Status;
    else if (['queued', 'running', 'succeeded', 'failed', 'cancelled'].includes(ev.type)) patch.status = ev.type as Status;
    for (const k of ['started_at', 'finished_at', 'error'] as const) if (k in inner) (patch as Record<string, unknown>)[k] = inner[k];
    upsert({ ...cur, ...patch });
    renderJobs();
    renderSelected();
    const now = state.jobs.get(id)!;
    if (!isActive(now)) {
      es.close();
      void api.job(id).then((j) => {
        upsert(j);
        renderJobs();
        renderSelected();
      });
    }
  };
  for (const type of ['message', 'progress', 'status', 'job', 'update', 'queued', 'running', 'succeeded', 'failed', 'cancelled', 'done', 'end']) {
    es.addEventListener(type, onEvent);
  }
  es.onerror = () => {
    // The list poll keeps the page current; stop retrying once the job has ended.
    const cur = state.jobs.get(id);
    if (!cur || !isActive(cur)) es.close();
  };
}

function openJob(id: string) {
  state.selected = id;
  if (location.hash !== `#job=${id}`) history.replaceState(null, '', `#job=${id}`);
  renderJobs();
  if (!state.jobs.has(id)) {
    void api
      .job(id)
      .then((j) => {
        upsert(j, true);
        renderJobs();
        renderSelected();
      })
      .catch(() => {
        $('result').replaceChildren(el('div', { class: 'card empty' }, el('h2', {}, 'Unknown job'), el('p', {}, `No job ${id} on this service.`)));
      });
    return;
  }
  renderSelected();
  if (!state.jobs.get(id)!.spec) void api.job(id).then((j) => (upsert(j), renderSelected()));
}

function specLines(j: Job): HTMLElement {
  const s = j.spec ?? {};
  const dist = (d: Record<string, unknown>) =>
    d.kind === 'normal' ? `Normal(mean ${d.mean}, std ${d.std})` : d.kind === 'uniform' ? `Uniform(${d.low}, ${d.high})` : JSON.stringify(d);
  const unc = (s.uncertain ?? []).map((u) => `${u.parameter} ~ ${dist(u.distribution)}`).join('; ');
  const t = s.time;
  const steps = t?.mesh_periods && t?.steps_per_period ? `${t.mesh_periods} mesh periods × ${t.steps_per_period} steps (${(t.mesh_periods * t.steps_per_period + 1).toLocaleString()} points)` : 'preset time grid';
  return el(
    'dl',
    { class: 'spec-summary' },
    el('dt', {}, 'uncertain'),
    el('dd', {}, unc || '–'),
    el('dt', {}, 'solvers'),
    el('dd', {}, summary(j) || '–'),
    el('dt', {}, 'time'),
    el('dd', {}, steps),
    el('dt', {}, 'preset'),
    el('dd', {}, String(s.preset ?? 'guerine2015') + (s.model && Object.keys(s.model).length ? ` with ${Object.keys(s.model).length} model override${Object.keys(s.model).length === 1 ? '' : 's'}` : '')),
  );
}

function renderSelected() {
  const id = state.selected;
  const j = id ? state.jobs.get(id) : null;
  const root = $('result');
  if (!j) return;
  follow(isActive(j) ? j.id : null);

  // Rebuild the header each time (cheap); keep the result view while the job stays succeeded.
  const took = duration(j.started_at, j.finished_at);
  const cancel = isActive(j) ? el('button', { type: 'button', class: 'secondary small danger', 'data-testid': 'cancel' }, 'Cancel job') : null;
  cancel?.addEventListener('click', async () => {
    try {
      await api.cancel(j.id);
    } catch {
      /* the next poll shows the truth */
    }
    void refreshJobs();
  });
  const header = el(
    'div',
    { class: 'card result-head', 'data-testid': 'job-head', 'data-status': j.status },
    el(
      'div',
      { class: 'card-head' },
      el('div', {}, el('h2', {}, jobName(j)), el('div', { class: 'job-id' }, `job ${j.id}`)),
      el('div', { class: 'head-right' }, badge(j.status), cancel),
    ),
    isActive(j) ? progressBar(j, true) : null,
    el(
      'div',
      { class: 'times' },
      el('span', {}, `created ${fmtTime(j.created_at)}`),
      j.started_at ? el('span', {}, `started ${fmtTime(j.started_at)}`) : null,
      j.finished_at ? el('span', {}, `finished ${fmtTime(j.finished_at)}`) : null,
      took !== null && j.started_at ? el('span', {}, `${isActive(j) ? 'running for' : 'took'} ${fmtSeconds(took)}`) : null,
    ),
    specLines(j),
    j.error ? el('div', { class: 'alert', 'data-testid': 'job-error' }, j.error) : null,
  );

  const keep = state.viewFor && state.viewFor.id === j.id && state.viewFor.status === 'succeeded' && j.status === 'succeeded' && state.view;
  const oldHead = root.querySelector('.result-head');
  if (keep && oldHead) {
    oldHead.replaceWith(header);
    return;
  }
  state.view?.destroy();
  state.view = null;
  state.viewFor = { id: j.id, status: j.status };
  const body =
    j.status === 'succeeded'
      ? (state.view = j.spec?.sweep ? new SweepView(j) : new ResultView(j)).root
      : el(
          'div',
          { class: 'card empty' },
          el(
            'p',
            {},
            isActive(j)
              ? 'The plots appear here as soon as the job has succeeded.'
              : j.status === 'failed'
                ? 'The job failed; see the message above.'
                : 'The job was cancelled before it finished.',
          ),
        );
  const card = el('div', { class: 'card result-card' }, body);
  root.replaceChildren(header, card);
}

// ---------------------------------------------------------------- start

// ---------------------------------------------------------------- the API token

function initToken() {
  const input = $<HTMLInputElement>('token');
  const message = $('auth-message');
  input.value = getToken();
  const apply = () => {
    setToken(input.value.trim());
    message.hidden = true;
    state.eventsFor = null;
    void refreshJobs();
    if (state.selected) follow(state.selected);
  };
  input.addEventListener('change', apply);
  input.addEventListener('keydown', (ev) => {
    if (ev.key === 'Enter') apply();
  });
  $('token-forget').addEventListener('click', () => {
    input.value = '';
    apply();
  });
  onAuthProblem((status, detail) => {
    message.textContent =
      status === 401
        ? `This service needs an API token (401: ${detail}). Paste a token from \`gearuq token create\` into the token field above.`
        : `Your token's role may not do this (403: ${detail}). A reader token can only read; submitting, cancelling and deleting need a submitter token, /metrics an admin one.`;
    message.className = status === 401 ? 'auth-message unauthorized' : 'auth-message forbidden';
    message.hidden = false;
  });
}

function init() {
  initToken();
  editor.setAttribute('wrap', 'off');
  editor.addEventListener('input', () => {
    if (errorLines.size) {
      errorLines = new Set();
      $('editor-wrap').classList.remove('invalid');
    }
    renderGutter();
  });
  editor.addEventListener('scroll', () => (gutter.scrollTop = editor.scrollTop));
  editor.addEventListener('keydown', (e) => {
    if (e.key === 'Enter' && (e.ctrlKey || e.metaKey)) {
      e.preventDefault();
      void submit();
    } else if (e.key === 'Tab' && !e.shiftKey) {
      e.preventDefault();
      editor.setRangeText('  ', editor.selectionStart, editor.selectionEnd, 'end');
      renderGutter();
    }
  });
  submitBtn.addEventListener('click', () => void submit());
  $('format').addEventListener('click', () => {
    try {
      setEditor(JSON.parse(editor.value) as Spec);
    } catch (e) {
      const at = parseErrorAt(editor.value, e);
      showErrors('This is not valid JSON', [{ path: '', message: `${(e as Error).message}${at ? ` (line ${at.line}, column ${at.col})` : ''}` }]);
    }
  });
  $('refresh').addEventListener('click', () => void refreshJobs());
  $('more').addEventListener('click', () => void olderJobs());
  renderGutter();
  void initTemplates();
  void refreshJobs().then(() => {
    const m = /job=([^&]+)/.exec(location.hash);
    if (m) openJob(decodeURIComponent(m[1]));
    schedulePoll();
  });
  void api.health().then(
    (ok) => {
      if (!ok) ($('health').textContent = 'service: unhealthy'), ($('health').className = 'health down');
    },
    () => undefined,
  );
  // The end-to-end test reads what the plots hold through this (and checks the histogram's range rule on
  // solvers no small job produces: a surrogate whose draws extrapolated far).
  (window as unknown as { __gearuq: unknown }).__gearuq = { inspect: () => state.view?.inspect() ?? null, state, histogramRange: { centralRange, massOutside } };
}

init();
