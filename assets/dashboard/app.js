// The quadtune dashboard: a client of the service's public API.
//
// Every value from the server reaches the page through textContent or an
// attribute set by the DOM API, never through innerHTML: escaping is by
// construction. The token (when the server needs one) lives in this tab's
// sessionStorage and travels only in the Authorization header; it is never
// put in a URL or a cookie. Server-sent events are read with fetch, because
// EventSource cannot send that header.
'use strict';

// ------------------------------------------------------------------ helpers

const $ = (sel, root = document) => root.querySelector(sel);

/** An element: h('td', {class: 'num'}, 'text', childNode, …). */
function h(tag, attrs, ...children) {
  const el = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs || {})) {
    if (v === undefined || v === null || v === false) continue;
    if (k.startsWith('on')) el.addEventListener(k.slice(2), v);
    else if (k === 'text') el.textContent = v;
    else el.setAttribute(k, v === true ? '' : String(v));
  }
  for (const c of children.flat()) {
    if (c === undefined || c === null || c === false) continue;
    el.append(c instanceof Node ? c : document.createTextNode(String(c)));
  }
  return el;
}

/** 6 significant digits, as the server's Markdown tables print them. */
function num(v) {
  if (v === null || v === undefined) return '—';
  if (typeof v !== 'number') return String(v);
  if (!Number.isFinite(v)) return String(v);
  if (v === 0) return '0';
  const a = Math.abs(v);
  if (a >= 1e-4 && a < 1e6) return String(Number(v.toPrecision(6)));
  return v.toExponential(5).replace(/\.?0+e/, 'e').replace('e+', 'e');
}

function change(tuned, start) {
  if (typeof tuned !== 'number' || typeof start !== 'number') return '—';
  if (tuned === start) return '0 %';
  if (start === 0) return 'new';
  const c = (100 * (tuned - start)) / Math.abs(start);
  return (c > 0 ? '+' : '') + c.toFixed(2) + ' %';
}

function rate(r) {
  return typeof r === 'number' && Number.isFinite(r) ? r.toFixed(1) : '—';
}

function duration(s) {
  if (s === null || s === undefined || !Number.isFinite(s)) return '—';
  s = Math.max(0, Math.round(s));
  const m = Math.floor(s / 60), r = s % 60;
  if (m >= 60) return Math.floor(m / 60) + ' h ' + (m % 60) + ' min';
  return m > 0 ? m + ' min ' + r + ' s' : r + ' s';
}

// One formatter for every date: creating one per call costs more than the
// rest of a 1 000-row list.
const DATE_FORMAT = new Intl.DateTimeFormat(undefined, {
  month: '2-digit', day: '2-digit', hour: '2-digit', minute: '2-digit', second: '2-digit',
});

function when(t) {
  if (!t) return '—';
  const d = new Date(t);
  return Number.isNaN(d.getTime()) ? String(t) : DATE_FORMAT.format(d);
}

function say(text) { $('#live').textContent = text; }

const TERMINAL = new Set(['succeeded', 'failed', 'cancelled']);
const STATUSES = ['queued', 'running', 'succeeded', 'failed', 'cancelled'];
const OPTIMIZERS = ['cmaes', 'lq-cmaes', 'nelder-mead', 'pso', 'sa', 'de', 'random'];
const FORMATS = [
  ['c', 'C header'], ['rust', 'Rust'], ['matlab', 'MATLAB'], ['json', 'JSON'],
  ['toml', 'TOML'], ['yaml', 'YAML'], ['markdown', 'Markdown'], ['csv', 'CSV'],
];
const FIRMWARE = new Set(['c', 'rust', 'matlab']);
const PLOTS = [
  ['trajectory_top', 'Trajectory, top view'], ['trajectory_3d', 'Trajectory in 3-D'],
  ['position_errors', 'Position errors'], ['attitude', 'Attitude'], ['inputs', 'Control inputs'],
  ['switching_gains', 'Switching gains'], ['mass', 'Mass'],
];
// The paper's tables: what the server's Markdown table puts in each.
const TABLES = [
  ['Table 4: IT2 fuzzy PID position loop', 'fpid', ['kp', 'ki', 'kd', 'ku']],
  ['Table 6: IASMC attitude loop', 'attitude', ['eps', 'phi_up', 'phi_down', 'alpha']],
];
const AXES = { fpid: ['x', 'y', 'z'], attitude: ['φ', 'θ', 'ψ'] };
const FOU_AXES = ['N', 'Z', 'P'];
// Series differ by line style and point shape as well as colour.
const STYLES = [
  { stroke: '#0b5cad', dash: [] }, { stroke: '#c2410c', dash: [10, 5] },
  { stroke: '#15803d', dash: [2, 4] }, { stroke: '#7e22ce', dash: [12, 4, 2, 4] },
  { stroke: '#374151', dash: [6, 2] },
];

// ------------------------------------------------------------------ the API

class ApiError extends Error {
  constructor(status, body) {
    super(body.message || 'HTTP ' + status);
    this.status = status;
    this.code = body.code;
    this.field = body.field;
  }
}

const auth = {
  key: 'quadtune.token',
  get token() { return sessionStorage.getItem(this.key); },
  set token(t) {
    if (t) sessionStorage.setItem(this.key, t); else sessionStorage.removeItem(this.key);
    $('#logout').hidden = !t;
  },
  headers(extra) {
    const hd = Object.assign({}, extra);
    const t = this.token;
    if (t) hd.Authorization = 'Bearer ' + t;
    return hd;
  },
};

let loginWaiters = [];

/** Asks for the token (once, however many calls are waiting for it). */
function askToken(message) {
  const dlg = $('#login');
  $('#login-error').textContent = message || '';
  if (!dlg.open) {
    dlg.showModal();
    $('#login-token').focus();
  }
  return new Promise((resolve) => loginWaiters.push(resolve));
}

async function request(method, path, { body, headers, raw, signal } = {}) {
  for (;;) {
    const hd = auth.headers(headers);
    if (body !== undefined) hd['Content-Type'] = 'application/json';
    const r = await fetch(path, {
      method, headers: hd, signal, credentials: 'omit', cache: 'no-store',
      body: body === undefined ? undefined : JSON.stringify(body),
    });
    if (r.status === 401) {
      const err = await errorBody(r);
      await askToken(auth.token ? 'The server refused that token: ' + err.message : '');
      continue;
    }
    if (!r.ok) throw new ApiError(r.status, await errorBody(r));
    if (raw) return r;
    const type = r.headers.get('content-type') || '';
    return type.includes('json') ? r.json() : r.text();
  }
}

async function errorBody(r) {
  try {
    const b = await r.json();
    if (b && b.error) return b.error;
  } catch (_) { /* not JSON */ }
  return { code: 'http_' + r.status, message: r.status + ' ' + r.statusText };
}

const api = {
  get: (path, opts) => request('GET', path, opts),
  post: (path, body, opts) => request('POST', path, Object.assign({ body }, opts)),
  del: (path, opts) => request('DELETE', path, opts),
};

function setupLogin() {
  $('#login-form').addEventListener('submit', async (ev) => {
    ev.preventDefault();
    const t = $('#login-token').value.trim();
    if (!t) { $('#login-error').textContent = 'Enter the token.'; return; }
    // Checked against an endpoint that needs it, so a wrong token is said here.
    const r = await fetch('/v1/objectives', {
      headers: { Authorization: 'Bearer ' + t }, credentials: 'omit', cache: 'no-store',
    });
    if (r.status === 401) {
      $('#login-error').textContent = 'The server refused that token.';
      $('#login-token').select();
      return;
    }
    auth.token = t;
    $('#login-token').value = '';
    $('#login').close();
    const waiters = loginWaiters;
    loginWaiters = [];
    waiters.forEach((w) => w());
  });
  $('#login').addEventListener('cancel', (ev) => ev.preventDefault());
  $('#logout').hidden = !auth.token;
  $('#logout').addEventListener('click', () => { auth.token = null; route(); });
}

/**
 * Reads a text/event-stream with the token header. Calls onEvent(name, data)
 * for each event; resolves when the stream ends or `signal` aborts.
 */
// `at.id` is the id of the last event with one (updated as events come);
// when set, it is sent as Last-Event-ID, and the server then starts with
// what the stream sent after it (what its store still holds).
async function streamEvents(path, onEvent, signal, at = {}) {
  const headers = { Accept: 'text/event-stream' };
  if (at.id) headers['Last-Event-ID'] = at.id;
  const r = await request('GET', path, { raw: true, signal, headers });
  const reader = r.body.pipeThrough(new TextDecoderStream()).getReader();
  let buf = '';
  for (;;) {
    const { value, done } = await reader.read();
    if (done) return;
    buf += value;
    let m;
    while ((m = /\r\n\r\n|\n\n|\r\r/.exec(buf))) {
      const block = buf.slice(0, m.index);
      buf = buf.slice(m.index + m[0].length);
      let name = 'message';
      const data = [];
      for (const line of block.split(/\r\n|\n|\r/)) {
        if (line.startsWith(':')) continue;
        const i = line.indexOf(':');
        const field = i < 0 ? line : line.slice(0, i);
        const val = i < 0 ? '' : line.slice(i + 1).replace(/^ /, '');
        if (field === 'event') name = val;
        else if (field === 'data') data.push(val);
        else if (field === 'id') at.id = val;
      }
      if (data.length) {
        let parsed;
        try { parsed = JSON.parse(data.join('\n')); } catch (_) { continue; }
        onEvent(name, parsed);
      }
    }
  }
}

/** Saves a response as a file, with the server's file name. */
async function download(path, fallbackName) {
  const r = await request('GET', path, { raw: true });
  const cd = r.headers.get('content-disposition') || '';
  const m = /filename="([^"]+)"/.exec(cd);
  const blob = await r.blob();
  const url = URL.createObjectURL(blob);
  const a = h('a', { href: url, download: m ? m[1] : fallbackName });
  document.body.append(a);
  a.click();
  a.remove();
  setTimeout(() => URL.revokeObjectURL(url), 10000);
}

// ------------------------------------------------------------------ charts

function chartWidth(el) {
  return Math.max(280, Math.min(1100, (el.clientWidth || el.parentElement.clientWidth || 600) - 4));
}

/** Tick labels of a log axis: the powers of ten only (uPlot ticks 1…9 × 10^k). */
function decades(u, vals) {
  const powers = vals.filter((v) => v > 0 && Math.abs(Math.log10(v) - Math.round(Math.log10(v))) < 1e-9);
  // Less than a decade in view: label every tick instead.
  if (powers.length < 2) return vals.map(num);
  return vals.map((v) => {
    if (!(v > 0)) return '';
    const e = Math.log10(v);
    return Math.abs(e - Math.round(e)) < 1e-9 ? (e === 0 ? '1' : '1e' + Math.round(e)) : '';
  });
}

const charts = new Set();
window.addEventListener('resize', () => {
  for (const c of charts) {
    if (!c.root.isConnected) { c.destroy(); charts.delete(c); continue; }
    c.setSize({ width: chartWidth(c.root.parentElement), height: c.height });
  }
});

/**
 * Destroys the charts inside `within` (every chart without it): uPlot
 * keeps a chart, and its data, until it is destroyed.
 */
function releaseCharts(within) {
  for (const c of charts) {
    if (!within || within.contains(c.root)) { c.destroy(); charts.delete(c); }
  }
}

/** Object URLs of the figures shown, revoked when their view goes. */
const figureUrls = new Set();

/**
 * A uPlot chart in `el`. series: [{label, points?, dash?, stroke?}], data:
 * [xs, ys1, ys2, …]. Log y by default.
 */
function chart(el, { xLabel, yLabel, series, data, logY = true, logX = false, height = 300 }) {
  releaseCharts(el);
  el.textContent = '';
  const opts = {
    width: chartWidth(el), height,
    scales: { x: { time: false, distr: logX ? 3 : 1 }, y: { distr: logY ? 3 : 1 } },
    axes: [
      { label: xLabel, values: logX ? decades : undefined },
      { label: yLabel, size: 70, values: logY ? decades : (u, vals) => vals.map(num) },
    ],
    legend: { live: true },
    series: [{ label: xLabel, value: (u, v) => num(v) }].concat(series.map((s, i) => {
      const st = STYLES[i % STYLES.length];
      const stroke = s.stroke || st.stroke;
      const base = { label: s.label, stroke, width: 2, value: (u, v) => num(v), spanGaps: true };
      if (s.points) {
        return Object.assign(base, {
          paths: () => null, width: 1,
          points: { show: true, size: 5, stroke, fill: s.fill || 'transparent', width: 1 },
        });
      }
      return Object.assign(base, { dash: s.dash || st.dash, points: { show: false } });
    })),
  };
  const u = new uPlot(opts, data, el);
  charts.add(u);
  return u;
}

function parseCsv(text) {
  const lines = text.split(/\r?\n/).filter((l) => l && !l.startsWith('#'));
  const head = lines.shift().split(',');
  return { head, rows: lines.map((l) => l.split(',').map(Number)) };
}

/** [indices, every cost, best so far] of a history.csv. */
function convergenceOf(csv) {
  const { head, rows } = parseCsv(csv);
  const ci = head.indexOf('cost');
  const xs = [], ys = [], best = [];
  let b = Infinity;
  rows.forEach((r, i) => {
    const c = r[ci];
    xs.push(i + 1);
    ys.push(c > 0 && Number.isFinite(c) ? c : null);
    if (Number.isFinite(c) && c < b) b = c;
    best.push(Number.isFinite(b) && b > 0 ? b : null);
  });
  return [xs, ys, best];
}

// ------------------------------------------------------------------ views

let current = { stop() {} };

function setView(name, title) {
  document.title = title + ' · quadtune';
  for (const a of document.querySelectorAll('[data-nav]')) {
    if (a.dataset.nav === name) a.setAttribute('aria-current', 'page');
    else a.removeAttribute('aria-current');
  }
  const main = $('#main');
  main.textContent = '';
  return main;
}

/** Appends the error to `main`; returns its element. */
function showError(main, e) {
  const box = h('p', { class: 'error-box', role: 'alert' }, e instanceof ApiError ? e.code + ': ' + e.message : String(e));
  main.append(box);
  return box;
}

function statusBadge(status) {
  return h('span', { class: 'status status-' + status, 'data-status': status }, status);
}

/**
 * The live convergence plot's points, `pts` = [evaluations, their costs,
 * the best so far], from the progress events: `add(recent, evaluations,
 * bestCost)` takes an event's listed evaluations ([n, cost] pairs) and
 * its counts, and says whether a point was added.
 */
function liveSeries() {
  const pts = [[], [], []];
  const positive = (c) => (c > 0 && Number.isFinite(c) ? c : null);
  // The best so far at evaluation n: the best of the evaluations shown,
  // and of each best cost the server reported at an evaluation count up
  // to n (`floors`: [count, best]; reached by then, at an evaluation this
  // page may not have been shown). A best reported at a later count is
  // not drawn under an earlier evaluation.
  let seenBest = Infinity;
  const floors = [];
  const bestAt = (n) => {
    let b = seenBest;
    for (const [e, c] of floors) if (e <= n && c < b) b = c;
    return b;
  };
  // Trailing points that only mark a best cost (no evaluation listed):
  // they give way to the evaluations they stood for when those arrive.
  let placeholders = 0;
  const last = () => pts[0][pts[0].length - 1];
  function add(recent, evals, bestCost) {
    let added = false;
    for (const [n, c] of recent || []) {
      while (placeholders > 0 && last() >= n) {
        pts[0].pop(); pts[1].pop(); pts[2].pop(); placeholders -= 1;
      }
      if (pts[0].length && n <= last()) continue;
      if (Number.isFinite(c) && c < seenBest) seenBest = c;
      pts[0].push(n); pts[1].push(positive(c)); pts[2].push(positive(bestAt(n)));
      placeholders = 0;
      added = true;
    }
    // No evaluations listed (the first event, or a re-read after lagging):
    // still show where the best cost stands.
    if (!added && evals > 0 && bestCost > 0 && !(pts[0].length && evals <= last())) {
      floors.push([evals, bestCost]);
      pts[0].push(evals); pts[1].push(null); pts[2].push(positive(bestAt(evals)));
      placeholders += 1;
      added = true;
    }
    return added;
  }
  return { pts, add };
}

// ---------------------------------------------------------------- job list

const LIST_PAGE = 100;
const LIST_MAX = 5000;

/**
 * Every job (newest first), page by page. The list is drawn once, whole:
 * drawing it page by page lays the table out ten times.
 */
async function fetchAllJobs(status, signal) {
  const jobs = [];
  let cursor = null;
  do {
    const q = new URLSearchParams({ limit: String(LIST_PAGE) });
    if (status) q.set('status', status);
    if (cursor) q.set('cursor', cursor);
    const page = await api.get('/v1/jobs?' + q, { signal });
    jobs.push(...page.jobs);
    cursor = page.next_cursor;
  } while (cursor && jobs.length < LIST_MAX);
  return jobs;
}

function jobsView(params) {
  const status = STATUSES.includes(params.get('status')) ? params.get('status') : '';
  const main = setView('jobs', 'Jobs');
  const filter = h('select', { id: 'status-filter' },
    h('option', { value: '' }, 'all'), STATUSES.map((s) => h('option', { value: s }, s)));
  filter.value = status;
  filter.addEventListener('change', () => { location.hash = '#/jobs' + (filter.value ? '?status=' + filter.value : ''); });
  const selected = new Set();
  const compareBtn = h('button', { type: 'button', id: 'compare', disabled: true }, 'Compare selected');
  compareBtn.addEventListener('click', () => { location.hash = '#/compare/' + [...selected].join(','); });
  const count = h('span', { class: 'muted', id: 'jobs-count' });
  main.append(
    h('h1', {}, 'Jobs'),
    h('div', { class: 'toolbar' },
      h('div', {}, h('label', { for: 'status-filter' }, 'Status'), filter),
      compareBtn, h('a', { href: '#/new' }, 'New job'), count));
  const tbody = h('tbody', { role: 'rowgroup' });
  // Explicit roles: the style sheet lays the rows out as a grid.
  const col = (text, cls) => h('th', { scope: 'col', role: 'columnheader', class: cls }, text);
  const table = h('table', { id: 'jobs-table', 'data-count': '', role: 'table', 'aria-label': 'Tuning jobs, newest first' },
    h('thead', { role: 'rowgroup' }, h('tr', { role: 'row' },
      col(h('span', { class: 'visually-hidden' }, 'Select')),
      col('Job'), col('Status'), col('Objective'), col('Optimiser', 'hide-narrow'),
      col('Progress'), col('Best cost', 'num'), col('Created', 'hide-narrow'),
      col('Started', 'hide-narrow'), col('Finished', 'hide-narrow'))),
    tbody);
  main.append(h('div', { class: 'scroll' }, table));
  const rows = new Map();
  // Rows are clones of one prototype: a 1 000-job list is built in a few
  // milliseconds, and refreshes touch only the cells that changed.
  const cell = (cls, ...c) => h('td', { role: 'cell', class: cls }, ...c);
  const proto = h('tr', { role: 'row' },
    cell(undefined, h('input', { type: 'checkbox' })), cell(undefined, h('a', { class: 'job-link' })),
    cell(undefined, statusBadge('queued')), cell(), cell('hide-narrow'),
    cell('prog', h('span', { class: 'meter', 'aria-hidden': 'true' }, h('span')), h('span')),
    cell('num'), cell('hide-narrow'), cell('hide-narrow'), cell('hide-narrow'));

  function makeRow(job) {
    const tr = proto.cloneNode(true);
    tr.dataset.id = job.id;
    const td = tr.cells;
    const box = td[0].firstChild;
    box.setAttribute('aria-label', 'Select job ' + job.id.slice(0, 8) + ' to compare');
    box.addEventListener('change', () => {
      if (box.checked) selected.add(job.id); else selected.delete(job.id);
      compareBtn.disabled = selected.size < 2;
    });
    const link = td[1].firstChild;
    link.href = '#/job/' + job.id;
    link.textContent = job.id.slice(0, 8);
    const cells = {
      status: td[2].firstChild, objective: td[3], optimizer: td[4],
      bar: td[5].firstChild.firstChild, evals: td[5].lastChild, best: td[6],
      created: td[7], started: td[8], finished: td[9],
    };
    return { tr, cells, box, key: '' };
  }

  function fill(row, job) {
    const p = job.progress || {};
    const key = [job.status, p.evaluations, job.best_cost, job.finished_at, job.started_at].join('|');
    if (key === row.key) return;
    row.key = key;
    const c = row.cells;
    c.status.className = 'status status-' + job.status;
    c.status.dataset.status = job.status;
    c.status.textContent = job.status;
    c.objective.textContent = job.objective || '—';
    c.optimizer.textContent = job.optimizer || '—';
    // A CSS bar rather than <progress>: a thousand of those cost more to lay
    // out than the rest of the table.
    c.bar.style.width = (100 * (p.fraction || 0)).toFixed(1) + '%';
    c.evals.textContent = ' ' + (p.evaluations || 0) + ' / ' + (p.budget || job.budget || 0);
    c.best.textContent = num(job.best_cost);
    c.created.textContent = when(job.created_at);
    c.started.textContent = when(job.started_at);
    c.finished.textContent = when(job.finished_at);
    row.box.disabled = job.status !== 'succeeded';
  }

  function render(jobs) {
    const seen = new Set();
    let prev = null;
    for (const job of jobs) {
      seen.add(job.id);
      let row = rows.get(job.id);
      if (!row) { row = makeRow(job); rows.set(job.id, row); }
      fill(row, job);
      const want = prev ? prev.nextSibling : tbody.firstChild;
      if (want !== row.tr) tbody.insertBefore(row.tr, want);
      prev = row.tr;
    }
    for (const [id, row] of rows) {
      if (!seen.has(id)) { row.tr.remove(); rows.delete(id); selected.delete(id); }
    }
    compareBtn.disabled = selected.size < 2;
    count.textContent = jobs.length >= LIST_MAX
      ? 'the newest ' + LIST_MAX + ' jobs'
      : jobs.length + (jobs.length === 1 ? ' job' : ' jobs');
    table.dataset.count = String(jobs.length);
    if (!jobs.length && !tbody.firstChild) {
      tbody.append(h('tr', { class: 'empty' }, h('td', { colspan: 10, class: 'muted' }, 'No jobs' + (status ? ' with status ' + status : '') + '.')));
    } else {
      for (const e of tbody.querySelectorAll('tr.empty')) if (jobs.length) e.remove();
    }
  }

  const ctl = new AbortController();
  let timer = null;
  let stopped = false;
  // The error of the last re-read, shown until one succeeds: a server
  // restarting or a network blip must not end the live list.
  let failure = null;
  async function refresh() {
    let wait = document.hidden ? 5000 : 2000;
    try {
      const jobs = await fetchAllJobs(status, ctl.signal);
      if (stopped) return;
      if (failure) { failure.remove(); failure = null; }
      render(jobs);
    } catch (e) {
      if (stopped || e.name === 'AbortError') return;
      if (failure) failure.remove();
      failure = showError(main, e);
      wait = 5000;
    }
    // Live without a reload: re-read while the view is open.
    if (!stopped) timer = setTimeout(refresh, wait);
  }
  refresh();
  return { stop() { stopped = true; ctl.abort(); clearTimeout(timer); } };
}

// ---------------------------------------------------------------- new job

function fieldTarget(field) {
  if (!field) return 'form';
  if (field === 'budget' || field === 'seed' || field === 'optimizer') return field;
  if (field.startsWith('objective')) return 'objective';
  return 'form';
}

function newJobView() {
  const main = setView('new', 'New job');
  const errors = {};
  const err = (name) => (errors[name] = h('p', { class: 'field-error', id: 'err-' + name, role: 'alert' }));
  const nameSel = h('select', { id: 'objective-name', 'aria-describedby': 'err-objective' });
  const info = h('div', { id: 'objective-info' });
  const text = h('textarea', { id: 'objective-text', spellcheck: 'false', 'aria-describedby': 'err-objective',
    placeholder: '{"name": "my-objective", "scenarios": […], "space": […]}' });
  const file = h('input', { id: 'objective-file', type: 'file', accept: '.json,application/json' });
  const srcNamed = h('input', { type: 'radio', name: 'source', id: 'source-named', value: 'named', checked: true });
  const srcInline = h('input', { type: 'radio', name: 'source', id: 'source-inline', value: 'inline' });
  const namedBox = h('div', {}, h('label', { for: 'objective-name' }, 'Shipped objective'), nameSel, info);
  const inlineBox = h('div', { hidden: true },
    h('label', { for: 'objective-text' }, 'Objective file (JSON)'), text,
    h('label', { for: 'objective-file' }, 'or upload one'), file);
  const budget = h('input', { id: 'budget', type: 'number', min: 1, step: 1, inputmode: 'numeric', 'aria-describedby': 'err-budget', placeholder: 'objective\'s' });
  const seed = h('input', { id: 'seed', type: 'number', min: 0, step: 1, inputmode: 'numeric', 'aria-describedby': 'err-seed', placeholder: 'objective\'s' });
  const opt = h('select', { id: 'optimizer', 'aria-describedby': 'err-optimizer' },
    h('option', { value: '' }, 'the objective\'s'), OPTIMIZERS.map((o) => h('option', { value: o }, o)));
  const submit = h('button', { type: 'submit', id: 'submit' }, 'Submit job');
  const form = h('form', { class: 'job', id: 'job-form', novalidate: true },
    h('fieldset', {}, h('legend', {}, 'Objective'),
      h('div', { class: 'choice' }, srcNamed, h('label', { for: 'source-named' }, 'a shipped objective'),
        srcInline, h('label', { for: 'source-inline' }, 'paste or upload a file')),
      namedBox, inlineBox, err('objective')),
    h('div', { class: 'grid2' },
      h('div', {}, h('label', { for: 'budget' }, 'Budget (evaluations)'), budget, err('budget')),
      h('div', {}, h('label', { for: 'seed' }, 'Seed'), seed, err('seed')),
      h('div', {}, h('label', { for: 'optimizer' }, 'Optimiser'), opt, err('optimizer'))),
    err('form'),
    h('div', {}, submit));
  main.append(h('h1', {}, 'New job'), form);

  const sync = () => {
    namedBox.hidden = !srcNamed.checked;
    inlineBox.hidden = srcNamed.checked;
  };
  srcNamed.addEventListener('change', sync);
  srcInline.addEventListener('change', sync);
  file.addEventListener('change', async () => {
    const f = file.files[0];
    if (f) { text.value = await f.text(); srcInline.checked = true; sync(); }
  });

  const showObjective = async () => {
    const name = nameSel.value;
    info.replaceChildren(h('p', { class: 'muted' }, 'Loading…'));
    try {
      const o = await api.get('/v1/objectives/' + encodeURIComponent(name));
      // An answer for an objective no longer selected is dropped.
      if (nameSel.value === name) info.replaceChildren(objectiveInfo(o));
    } catch (e) {
      if (nameSel.value === name) info.replaceChildren(h('p', { class: 'error-box' }, e.message));
    }
  };
  nameSel.addEventListener('change', showObjective);
  api.get('/v1/objectives').then((r) => {
    nameSel.replaceChildren(...r.objectives.map((o) => h('option', { value: o.name }, o.name)));
    if (r.objectives.some((o) => o.name === 'paper')) nameSel.value = 'paper';
    showObjective();
  }).catch((e) => showError(main, e));

  const clear = () => {
    for (const e of Object.values(errors)) e.textContent = '';
    for (const el of form.querySelectorAll('[aria-invalid]')) el.removeAttribute('aria-invalid');
  };
  const control = { objective: () => (srcNamed.checked ? nameSel : text), budget: () => budget, seed: () => seed, optimizer: () => opt };
  const fail = (target, message) => {
    errors[target].textContent = message;
    const c = control[target] && control[target]();
    if (c) { c.setAttribute('aria-invalid', 'true'); c.focus(); }
  };

  form.addEventListener('submit', async (ev) => {
    ev.preventDefault();
    clear();
    const body = {};
    if (srcNamed.checked) body.objective = nameSel.value;
    else {
      try { body.objective = JSON.parse(text.value); } catch (e) {
        fail('objective', 'objective: not valid JSON (' + e.message + ')');
        return;
      }
    }
    const whole = (input, name) => {
      if (input.value.trim() === '') return undefined;
      const n = Number(input.value);
      if (!Number.isFinite(n)) throw [name, name + ': must be a whole number'];
      return n;
    };
    try {
      const b = whole(budget, 'budget'), s = whole(seed, 'seed');
      if (b !== undefined) body.budget = b;
      if (s !== undefined) body.seed = s;
    } catch ([name, message]) { fail(name, message); return; }
    if (opt.value) body.optimizer = opt.value;
    submit.disabled = true;
    try {
      // One key per submission: a double click or a retry cannot make two jobs.
      const key = 'dash-' + (crypto.randomUUID ? crypto.randomUUID() : String(Math.random()).slice(2));
      const view = current;
      const job = await api.post('/v1/jobs', body, { headers: { 'Idempotency-Key': key } });
      say('Job ' + job.id.slice(0, 8) + ' submitted');
      // Not if the user went elsewhere while it was on its way (or came
      // back to a new form).
      if (current === view) location.hash = '#/job/' + job.id;
    } catch (e) {
      if (e instanceof ApiError) {
        const target = fieldTarget(e.field);
        fail(target, (e.field ? e.field + ': ' : '') + e.message);
      } else fail('form', String(e));
    } finally { submit.disabled = false; }
  });
  return { stop() {} };
}

function objectiveInfo(o) {
  const space = Array.isArray(o.space) ? o.space : [];
  const budget = o.optimizer && o.optimizer.budget;
  return h('div', {},
    h('p', { id: 'objective-description' }, o.description || ''),
    h('p', { class: 'muted' },
      'controller ' + (o.controller || 'iasmc') + '; scenarios ' +
      (o.scenarios || []).map((s) => s.name).join(', ') + '; combine ' + (o.combine || 'mean') +
      (budget ? '; default budget ' + budget : '')),
    h('div', { class: 'scroll' }, h('table', { id: 'objective-space' },
      h('caption', {}, 'Search space'),
      h('thead', {}, h('tr', {}, ['Gain', 'Axes', 'Low', 'High', 'Scale'].map((t) => h('th', { scope: 'col' }, t)))),
      h('tbody', {}, space.map((d) => h('tr', {},
        h('td', {}, h('code', {}, d.path)), h('td', {}, (d.axes || ['all']).join(', ')),
        h('td', { class: 'num' }, [].concat(d.low).map(num).join(', ')),
        h('td', { class: 'num' }, [].concat(d.high).map(num).join(', ')),
        h('td', {}, d.scale || 'log')))))));
}

// ---------------------------------------------------------------- one job

function facts(list) {
  return h('dl', { class: 'facts' }, list.map(([k, v, id]) => h('div', {}, h('dt', {}, k), h('dd', { id }, v))));
}

function jobView(id) {
  const main = setView('', 'Job ' + id.slice(0, 8));
  const ctl = new AbortController();
  let stopped = false;
  const state = { job: null };
  const head = h('div');
  const body = h('div');
  main.append(h('h1', {}, 'Job ', h('code', {}, id)), head, body);

  function renderHead(job) {
    head.replaceChildren(
      h('p', {}, statusBadge(job.status), ' ', job.objective || '', ' · ', job.optimizer || '',
        ' · seed ', String(job.seed), ' · budget ', String(job.budget),
        job.attempt > 1 ? ' · attempt ' + job.attempt : ''),
      facts([['Created', when(job.created_at)], ['Started', when(job.started_at)], ['Finished', when(job.finished_at)]]),
      job.error ? h('p', { class: 'error-box', id: 'job-error' }, job.error) : '',
      TERMINAL.has(job.status) ? h('div', { class: 'toolbar' }, deleteButton(job)) : '');
  }

  // Only a finished job can go (the server refuses a queued or running one):
  // after a confirmation, its row and files, then back to the list.
  function deleteButton(job) {
    const btn = h('button', { type: 'button', class: 'danger', id: 'delete-job' }, 'Delete job');
    btn.addEventListener('click', async () => {
      const what = 'Delete job ' + id.slice(0, 8) + ' (' + job.status + ', ' + (job.objective || '') +
        ')? Its result, history, plots and exports are removed from the server; this cannot be undone.';
      if (!window.confirm(what)) return;
      btn.disabled = true;
      const view = current;
      try {
        await api.del('/v1/jobs/' + id);
      } catch (e) {
        // Already gone (another tab, retention) is what was asked for.
        if (!(e instanceof ApiError && e.status === 404)) {
          showError(head, e);
          btn.disabled = false;
          return;
        }
      }
      say('Deleted job ' + id.slice(0, 8));
      if (current === view) location.hash = '#/jobs';
    });
    return btn;
  }

  async function running(job) {
    const p = job.progress || {};
    const prog = h('progress', { id: 'job-progress', max: 1, value: p.fraction || 0, 'aria-label': 'progress' });
    const cancel = h('button', { type: 'button', class: 'danger', id: 'cancel' }, 'Cancel job');
    // Every evaluation rides on the progress events (`recent`), so the plot
    // is the finished job's one, live.
    const chartEl = h('div', { class: 'chart', id: 'live-chart', 'data-points': '0' });
    body.replaceChildren(
      h('div', { class: 'bar' }, prog),
      facts([
        ['Evaluations', (p.evaluations || 0) + ' / ' + (p.budget || job.budget), 'progress-evals'],
        ['Evaluations/s', rate(p.evaluations_per_second), 'progress-rate'],
        ['Time left', duration(p.seconds_left), 'progress-left'],
        ['Best cost', num(job.best_cost), 'progress-best'],
      ]),
      h('div', { class: 'toolbar' }, cancel),
      h('h2', {}, 'Convergence (live)'), chartEl);
    let u = null;
    const series = liveSeries();
    const pts = series.pts;
    const addPoints = (recent, evals, bestCost) => {
      if (!series.add(recent, evals, bestCost)) return;
      if (!u) {
        u = chart(chartEl, {
          xLabel: 'evaluation', yLabel: 'cost',
          series: [{ label: 'every evaluation', points: true, stroke: '#6b7280' }, { label: 'best so far' }],
          data: pts,
        });
      } else u.setData(pts);
      chartEl.dataset.points = String(pts[0].length);
      chartEl.dataset.first = String(pts[0][0]);
      chartEl.dataset.evaluations = String(pts[1].filter((c) => c !== null).length);
    };
    const show = (q) => {
      prog.value = q.fraction || 0;
      $('#progress-evals').textContent = q.evaluations + ' / ' + q.budget;
      $('#progress-rate').textContent = rate(q.evaluations_per_second);
      $('#progress-left').textContent = duration(q.seconds_left);
      $('#progress-best').textContent = num(q.best_cost);
      addPoints(q.recent, q.evaluations, q.best_cost);
    };
    addPoints([], p.evaluations, job.best_cost);
    cancel.addEventListener('click', async () => {
      cancel.disabled = true;
      try {
        const j = await api.post('/v1/jobs/' + id + '/cancel');
        say('Cancel requested');
        renderHead(j);
      } catch (e) { showError(body, e); cancel.disabled = false; }
    });
    let ended = null;
    // The first connection asks for every cost from the start (`0.0`: an
    // id of no evaluation, of an attempt no later than any), so the plot
    // also has the evaluations made before the page was opened; a
    // reconnect resumes after the last progress event (Last-Event-ID), so
    // it gets the evaluations it missed. Both come from the store's
    // checkpointed history first, then from the job's events (a job that
    // writes no checkpoint: its live costs, after the server's 5 s wait).
    const at = { id: '0.0' };
    while (!stopped && !ended) {
      try {
        await streamEvents('/v1/jobs/' + id + '/events', (name, data) => {
          if (name === 'progress') show(data);
          else if (name === 'status') { renderHead(data); if (data.progress) show(data.progress); }
          else if (name === 'end') ended = data;
        }, ctl.signal, at);
      } catch (e) {
        if (stopped || e.name === 'AbortError') return;
        // The job is gone (deleted, swept) or the request is refused:
        // reconnecting cannot help; read the job again, which says so.
        if (e instanceof ApiError && e.status >= 400 && e.status < 500) {
          load();
          return;
        }
      }
      if (!ended && !stopped) await new Promise((r) => setTimeout(r, 1000));
    }
    if (ended && !stopped) {
      say('Job ' + ended.status);
      load();
    }
  }

  async function load() {
    try {
      const job = await api.get('/v1/jobs/' + id, { signal: ctl.signal });
      if (stopped) return;
      state.job = job;
      renderHead(job);
      if (!TERMINAL.has(job.status)) return running(job);
      if (job.status !== 'succeeded') {
        body.replaceChildren(h('p', { class: 'muted' }, 'This job ' + job.status + ': it has no result.'));
        return;
      }
      const result = await api.get('/v1/jobs/' + id + '/result', { signal: ctl.signal });
      if (stopped) return;
      finished(body, job, result);
    } catch (e) {
      if (!stopped && e.name !== 'AbortError') showError(body, e);
    }
  }
  load();
  return { stop() { stopped = true; ctl.abort(); } };
}

/** Rows of a paper-style table: [section, name, axis index, label, start, tuned]. */
function gainRows(tuned, start, section, names) {
  const out = [];
  const sec = tuned[section] || {};
  for (const name of names) {
    const v = sec[name];
    if (v === undefined) continue;
    const s = (start[section] || {})[name];
    if (Array.isArray(v)) {
      const axes = name === 'fou' ? FOU_AXES : AXES[section] || [];
      v.forEach((x, i) => out.push([section, name, i, axes[i] || String(i), Array.isArray(s) ? s[i] : undefined, x]));
    } else out.push([section, name, null, '', s, v]);
  }
  return out;
}

function otherNames(gains, section, taken) {
  return Object.keys(gains[section] || {}).filter((n) => !taken.includes(n));
}

function gainTable(caption, rows, id) {
  return h('div', { class: 'scroll' }, h('table', { class: 'gains', id },
    h('caption', {}, caption),
    h('thead', {}, h('tr', {}, h('th', { scope: 'col' }, 'Gain'), h('th', { scope: 'col' }, 'Axis'),
      h('th', { scope: 'col', class: 'num' }, 'Start'), h('th', { scope: 'col', class: 'num' }, 'Tuned'),
      h('th', { scope: 'col', class: 'num' }, 'Change'))),
    h('tbody', {}, rows.map(([section, name, i, axis, s, t]) => {
      const path = section + '.' + name + (i === null ? '' : '[' + i + ']');
      return h('tr', { 'data-path': path },
        h('th', { scope: 'row' }, h('code', {}, section + '.' + name)), h('td', {}, axis),
        h('td', { class: 'num start', 'data-value': s, title: String(s) }, num(s)),
        h('td', { class: 'num tuned', 'data-value': t, title: String(t) }, num(t)),
        h('td', { class: 'num' }, change(t, s)));
    }))));
}

function paperTables(tuned, start) {
  const out = TABLES.map(([caption, section, names], k) => gainTable(caption, gainRows(tuned, start, section, names), 'table-' + (k ? 6 : 4)));
  const rest = [];
  for (const [, section, names] of TABLES) rest.push(...gainRows(tuned, start, section, otherNames(tuned, section, names)));
  for (const section of Object.keys(tuned)) {
    if (!TABLES.some((t) => t[1] === section)) rest.push(...gainRows(tuned, start, section, Object.keys(tuned[section] || {})));
  }
  if (rest.length) out.push(gainTable('Other gains', rest, 'table-other'));
  return out;
}

const METRICS = [
  ['cost', 'cost J'], ['ise_pos', 'ISE position'], ['ise_att', 'ISE attitude'],
  ['tv_att', 'TV attitude inputs'], ['tv_thr', 'TV thrust'], ['t_f', 't_f (s)'], ['diverged', 'diverged'],
];

function scenarioTables(scenarios) {
  return scenarios.map((s, k) => {
    const before = s.before || {}, after = s.after || {};
    const name = s.name || after.scenario || 'scenario ' + (k + 1);
    return h('div', { class: 'scroll' }, h('table', { class: 'metrics', 'data-scenario': name },
      h('caption', {}, name + (after.seed !== undefined ? ' (seed ' + after.seed + ')' : '')),
      h('thead', {}, h('tr', {}, ['Metric', 'Start', 'Tuned', 'Change'].map((t, i) => h('th', { scope: 'col', class: i ? 'num' : undefined }, t)))),
      h('tbody', {}, METRICS.filter(([m]) => m in before || m in after).map(([m, label]) => h('tr', {},
        h('th', { scope: 'row' }, label),
        h('td', { class: 'num' }, typeof before[m] === 'boolean' ? (before[m] ? 'yes' : 'no') : num(before[m])),
        h('td', { class: 'num' }, typeof after[m] === 'boolean' ? (after[m] ? 'yes' : 'no') : num(after[m])),
        h('td', { class: 'num' }, typeof after[m] === 'number' ? change(after[m], before[m]) : ''))))));
  });
}

/** The robust validation, when the result has one. */
function validationSection(v) {
  if (!v || typeof v !== 'object') return [];
  const passed = v.passed === true;
  const rows = ['mean', 'p90', 'worst', 'diverged'];
  const cell = (x) => (typeof x === 'boolean' ? (x ? 'yes' : 'no') : num(x));
  const start = v.start || {}, tuned = v.tuned || {};
  return [
    h('h2', {}, 'Validation on unseen flights'),
    h('p', {}, h('span', { class: 'verdict ' + (passed ? 'pass' : 'fail'), id: 'validation-verdict' },
      passed ? '✓ passed' : '✗ failed'),
    v.flights !== undefined ? ' on ' + (Array.isArray(v.flights) ? v.flights.length : v.flights) + ' flights' : ''),
    h('div', { class: 'scroll' }, h('table', { id: 'validation-table' },
      h('thead', {}, h('tr', {}, ['', 'Start', 'Tuned', 'Change'].map((t, i) => h('th', { scope: 'col', class: i ? 'num' : undefined }, t)))),
      h('tbody', {}, rows.filter((r) => r in start || r in tuned).map((r) => h('tr', {},
        h('th', { scope: 'row' }, r), h('td', { class: 'num' }, cell(start[r])), h('td', { class: 'num' }, cell(tuned[r])),
        h('td', { class: 'num' }, typeof tuned[r] === 'number' && r !== 'diverged' ? change(tuned[r], start[r]) : '')))))),
    ...rejectedSection(v),
  ];
}

/** The candidates validated before the offered gains, all failed: when the
 * optimiser's best failed, the run tried its earlier incumbents. */
function rejectedSection(v) {
  const rejected = Array.isArray(v.rejected) ? v.rejected : [];
  if (!rejected.length) return [];
  const first = rejected[0];
  const note = v.passed === true
    ? "These are not the optimiser's best: the candidates below failed, the optimiser's best (evaluation " +
      first.evaluation + ', cost ' + num(first.cost) + ') first; the tuned gains are the run\'s latest earlier incumbent that passed.'
    : "The run's " + rejected.length + ' latest earlier incumbents failed too.';
  const cols = ['Evaluation', 'Training cost', 'mean', 'p90', 'worst', 'diverged'];
  return [
    h('p', { id: 'validation-rejected' }, note),
    h('div', { class: 'scroll' }, h('table', { id: 'validation-rejected-table' },
      h('thead', {}, h('tr', {}, cols.map((t) => h('th', { scope: 'col', class: 'num' }, t)))),
      h('tbody', {}, rejected.map((r) => h('tr', { 'data-evaluation': String(r.evaluation) },
        [r.evaluation, num(r.cost), ...['mean', 'p90', 'worst', 'diverged'].map((m) => num((r.tuned || {})[m]))]
          .map((x) => h('td', { class: 'num' }, String(x)))))))),
  ];
}

/** Points of a Pareto front, whatever of the plausible shapes it has. */
/** The points of `GET /v1/jobs/{id}/pareto`: objectives by metric name. */
function frontPoints(front) {
  if (!front || !Array.isArray(front.points)) return null;
  const names = front.metrics || [];
  return front.points.map((p, i) => ({
    index: i,
    evaluation: p.evaluation,
    knee: i === front.knee,
    objectives: Object.fromEntries((p.objectives || []).map((v, k) => [names[k] || 'f' + (k + 1), v])),
    gains: p.gains,
  }));
}

function frontSection(points, startGains) {
  if (!points || !points.length) return [];
  const names = Object.keys(points[0].objectives);
  const picked = h('div', { id: 'pareto-picked' });
  const order = points.map((p, i) => i).sort((a, b) => points[a].objectives[names[0]] - points[b].objectives[names[0]]);
  const chartEl = h('div', { class: 'chart', id: 'pareto-chart' });
  const rows = order.map((i) => {
    const p = points[i];
    const btn = h('button', { type: 'button', class: 'secondary' }, 'Show gains');
    const label = String(i) + (p.knee ? ' (knee)' : '');
    const tr = h('tr', { 'data-index': String(i) }, h('td', { class: 'num' }, label), names.map((n) => h('td', { class: 'num' }, num(p.objectives[n]))), h('td', {}, p.gains ? btn : ''));
    btn.addEventListener('click', () => {
      for (const r of tr.parentElement.children) r.classList.remove('picked');
      tr.classList.add('picked');
      picked.replaceChildren(h('h3', {}, 'Point ' + label + ', evaluation ' + p.evaluation),
        h('p', { class: 'muted' }, 'Export it with quadtune export RUN --pick index:' + i + ', or the API\'s export?pick=index:' + i + '.'),
        ...paperTables(p.gains, startGains || {}));
    });
    return tr;
  });
  const out = [h('h2', {}, 'Pareto front (' + points.length + ' points, log-log)'), chartEl,
    h('div', { class: 'scroll' }, h('table', { id: 'pareto-table' },
      h('thead', {}, h('tr', {}, h('th', { scope: 'col' }, '#'), names.map((n) => h('th', { scope: 'col', class: 'num' }, n)), h('th', {}, ''))),
      h('tbody', {}, rows))), picked];
  if (names.length >= 2) {
    queueMicrotask(() => chart(chartEl, {
      xLabel: names[0], yLabel: names[1], logX: true, height: 320,
      series: [{ label: 'front', points: true }],
      data: [order.map((i) => points[i].objectives[names[0]]), order.map((i) => points[i].objectives[names[1]])],
    }));
  }
  return out;
}

function figureSection(id, scenarios) {
  const names = scenarios.map((s) => s.name || (s.after || {}).scenario).filter(Boolean);
  if (!names.length) return [];
  const sel = h('select', { id: 'figure-scenario' }, names.map((n) => h('option', { value: n }, n)));
  const grid = h('div', { class: 'figures', id: 'figures' });
  const urls = [];
  const load = async () => {
    urls.splice(0).forEach((u) => { URL.revokeObjectURL(u); figureUrls.delete(u); });
    grid.replaceChildren();
    const scenario = sel.value;
    for (const [name, caption] of PLOTS) {
      const fig = h('figure', { hidden: true });
      grid.append(fig);
      request('GET', '/v1/jobs/' + id + '/plots/' + name + '.png?scenario=' + encodeURIComponent(scenario), { raw: true })
        .then((r) => r.blob())
        .then((b) => {
          if (sel.value !== scenario) return;
          const url = URL.createObjectURL(b);
          urls.push(url);
          figureUrls.add(url);
          fig.append(h('img', { src: url, alt: caption + ' on ' + scenario + ': start gains against tuned gains' }), h('figcaption', {}, caption));
          fig.hidden = false;
        })
        .catch(() => fig.remove()); // this scenario has no such figure (mass on a fixed-mass flight)
    }
  };
  sel.addEventListener('change', load);
  load();
  return [h('h2', {}, 'The paper\'s figures: start against tuned'),
    h('div', { class: 'toolbar' }, h('div', {}, h('label', { for: 'figure-scenario' }, 'Scenario'), sel)), grid];
}

function reproduceCommand(job, summary) {
  const parts = ['quadtune', 'tune', job.objective || summary.objective || 'OBJECTIVE',
    '--optimizer', job.optimizer || summary.optimizer, '--budget', String(job.budget || summary.budget),
    '--seed', String(job.seed !== undefined ? job.seed : summary.seed)];
  // Objective names are [a-z0-9_-]; quote anything else for a POSIX shell.
  return parts.map((p) => (/^[A-Za-z0-9_.\/-]+$/.test(p) ? p : "'" + String(p).replace(/'/g, "'\\''") + "'")).join(' ');
}

function finished(body, job, result) {
  const id = job.id;
  const summary = result.summary || {};
  const start = result.baseline_gains || {};
  const tuned = result.gains || summary.gains || {};
  const convEl = h('div', { class: 'chart', id: 'convergence-chart' });
  // A trade-off job's summary says it has a front; only then ask for it.
  const frontEl = h('div', { id: 'pareto-section' });
  if (summary.front) {
    api.get('/v1/jobs/' + id + '/pareto')
      .then((front) => frontEl.replaceChildren(...frontSection(frontPoints(front), start)))
      .catch((e) => frontEl.replaceChildren(h('p', { class: 'muted' }, 'No front: ' + e.message)));
  }
  // Gains that failed validation go to firmware only when the person says
  // so, as `quadtune export --allow-unvalidated` and the API require.
  const unvalidated = !!(result.validation && result.validation.passed === false);
  const downloads = h('div', { class: 'downloads' }, FORMATS.map(([f, label]) => {
    const b = h('button', { type: 'button', class: 'secondary', 'data-format': f }, label);
    b.addEventListener('click', () => {
      let path = '/v1/jobs/' + id + '/export?format=' + f;
      if (unvalidated && FIRMWARE.has(f)) {
        if (!window.confirm('These gains FAILED validation on flights the optimiser never saw. Export them to firmware anyway?')) return;
        path += '&allow_unvalidated=true';
      }
      download(path, 'quadtune.' + f).catch((e) => showError(body, e));
    });
    return b;
  }));
  const cmd = reproduceCommand(job, summary);
  body.replaceChildren(
    facts([
      ['Best cost', num(result.best_cost), 'result-best'],
      ['Start cost', num(result.baseline_cost), 'result-start'],
      ['Change', change(result.best_cost, result.baseline_cost)],
      ['Evaluations', String(summary.evaluations !== undefined ? summary.evaluations : '—')],
      ['Stopped', summary.stop || '—'],
      ['Controller', summary.controller || '—'],
    ]),
    h('h2', {}, 'Convergence'), convEl,
    h('h2', {}, 'Tuned gains'), h('div', { class: 'tables' }, ...paperTables(tuned, start)),
    ...validationSection(result.validation),
    frontEl,
    h('h2', {}, 'Each scenario before and after'), h('div', { class: 'tables' }, ...scenarioTables(result.scenarios || [])),
    h('h2', {}, 'Download the gains'),
    ...(unvalidated ? [h('p', { class: 'verdict fail', id: 'download-warning' },
      '✗ These gains failed validation: the firmware formats (C, Rust, MATLAB) ask for confirmation.')] : []),
    downloads,
    h('h2', {}, 'Reproduce from the command line'),
    h('pre', { class: 'cmd', id: 'reproduce' }, cmd),
    h('p', { class: 'muted' }, 'For an objective you pasted or uploaded, give its file instead of the name.'),
    ...figureSection(id, result.scenarios || []));
  api.get('/v1/jobs/' + id + '/history').then((csv) => {
    const [xs, ys, best] = convergenceOf(csv);
    chart(convEl, {
      xLabel: 'evaluation', yLabel: 'cost',
      series: [{ label: 'every evaluation', points: true, stroke: '#6b7280' }, { label: 'best so far' }],
      data: [xs, ys, best],
    });
    convEl.dataset.points = String(xs.length);
  }).catch((e) => convEl.replaceChildren(h('p', { class: 'muted' }, 'No history: ' + e.message)));
}

// ---------------------------------------------------------------- compare

function compareView(ids) {
  const main = setView('', 'Compare');
  main.append(h('h1', {}, 'Compare ' + ids.length + ' jobs'));
  if (ids.length < 2) {
    main.append(h('p', {}, 'Pick two or more finished jobs in the ', h('a', { href: '#/jobs?status=succeeded' }, 'job list'), '.'));
    return { stop() {} };
  }
  let stopped = false;
  (async () => {
    try {
      const items = await Promise.all(ids.map(async (id) => {
        const [job, result, csv] = await Promise.all([
          api.get('/v1/jobs/' + id), api.get('/v1/jobs/' + id + '/result'),
          api.get('/v1/jobs/' + id + '/history').catch(() => ''),
        ]);
        const front = result.summary && result.summary.front
          ? await api.get('/v1/jobs/' + id + '/pareto').catch(() => null) : null;
        return { job, result, csv, front };
      }));
      if (stopped) return;
      const label = (it, k) => (k + 1) + ': ' + it.job.id.slice(0, 8) + ' ' + (it.job.objective || '');
      const summary = h('table', { id: 'compare-summary' },
        h('thead', {}, h('tr', {}, h('th', {}, ''), items.map((it, k) => h('th', { scope: 'col', class: 'num' }, h('a', { href: '#/job/' + it.job.id }, label(it, k)))))),
        h('tbody', {}, [
          ['optimiser', (it) => it.job.optimizer], ['seed', (it) => String(it.job.seed)], ['budget', (it) => String(it.job.budget)],
          ['start cost', (it) => num(it.result.baseline_cost)], ['best cost', (it) => num(it.result.best_cost)],
          ['change', (it) => change(it.result.best_cost, it.result.baseline_cost)],
        ].map(([k, f]) => h('tr', {}, h('th', { scope: 'row' }, k), items.map((it) => h('td', { class: 'num' }, f(it)))))));
      const gains = [];
      const first = items[0].result.gains || {};
      const start = items[0].result.baseline_gains || {};
      for (const section of Object.keys(first)) {
        for (const [sec, name, i, axis, s] of gainRows(first, start, section, Object.keys(first[section] || {}))) {
          const vals = items.map((it) => {
            const v = ((it.result.gains || {})[sec] || {})[name];
            return Array.isArray(v) ? v[i] : v;
          });
          const differs = vals.some((v) => v !== s);
          gains.push(h('tr', { class: differs ? '' : 'same' }, h('th', { scope: 'row' }, h('code', {}, sec + '.' + name), ' ', axis),
            h('td', { class: 'num' }, num(s)), vals.map((v) => h('td', { class: 'num' }, num(v)))));
        }
      }
      const gainTableEl = h('table', { id: 'compare-gains' },
        h('caption', {}, 'Tuned gains (start: the first job\'s)'),
        h('thead', {}, h('tr', {}, h('th', {}, 'Gain'), h('th', { class: 'num' }, 'Start'), items.map((it, k) => h('th', { class: 'num' }, label(it, k))))),
        h('tbody', {}, gains));
      const convEl = h('div', { class: 'chart', id: 'compare-chart' });
      main.append(h('div', { class: 'scroll' }, summary), h('h2', {}, 'Convergence (best so far)'), convEl,
        h('h2', {}, 'Gains'), h('div', { class: 'scroll' }, gainTableEl));
      const curves = items.map((it) => (it.csv ? convergenceOf(it.csv) : [[], [], []]));
      const n = Math.max(1, ...curves.map((c) => c[0].length));
      const xs = Array.from({ length: n }, (_, i) => i + 1);
      chart(convEl, {
        xLabel: 'evaluation', yLabel: 'best cost',
        series: items.map((it, k) => ({ label: label(it, k) })),
        data: [xs, ...curves.map((c) => xs.map((x, i) => (i < c[2].length ? c[2][i] : null)))],
      });
      // Each front keeps its job's column (label and colour), also when
      // some of the jobs have none.
      const fronts = items.map((it, k) => ({ it, k, pts: frontPoints(it.front) })).filter((f) => f.pts && f.pts.length);
      if (fronts.length) {
        const names = Object.keys(fronts[0].pts[0].objectives);
        const all = [...new Set(fronts.flatMap((f) => f.pts.map((p) => p.objectives[names[0]])))].sort((a, b) => a - b);
        const fEl = h('div', { class: 'chart', id: 'compare-fronts' });
        main.append(h('h2', {}, 'Pareto fronts'), fEl);
        chart(fEl, {
          xLabel: names[0], yLabel: names[1], logX: true,
          series: fronts.map(({ it, k }) => ({ label: label(it, k), points: true, stroke: STYLES[k % STYLES.length].stroke, fill: k % 2 ? STYLES[k % STYLES.length].stroke : 'transparent' })),
          data: [all, ...fronts.map((f) => { const m = new Map(f.pts.map((p) => [p.objectives[names[0]], p.objectives[names[1]]])); return all.map((x) => (m.has(x) ? m.get(x) : null)); })],
        });
      }
    } catch (e) { if (!stopped) showError(main, e); }
  })();
  return { stop() { stopped = true; } };
}

// ------------------------------------------------------------------ routing

function route() {
  current.stop();
  releaseCharts();
  for (const u of figureUrls) URL.revokeObjectURL(u);
  figureUrls.clear();
  const hash = location.hash.replace(/^#\/?/, '');
  const [path, query] = hash.split('?');
  const params = new URLSearchParams(query || '');
  const parts = path.split('/');
  if (parts[0] === 'new') current = newJobView();
  else if (parts[0] === 'job' && /^[0-9a-f]{32}$/.test(parts[1] || '')) current = jobView(parts[1]);
  else if (parts[0] === 'compare') current = compareView((parts[1] || '').split(',').filter((x) => /^[0-9a-f]{32}$/.test(x)));
  else current = jobsView(params);
  const main = $('#main');
  if (document.activeElement && document.activeElement !== document.body && !main.contains(document.activeElement)) main.focus();
}

window.addEventListener('hashchange', route);
document.addEventListener('DOMContentLoaded', () => {
  setupLogin();
  route();
});
