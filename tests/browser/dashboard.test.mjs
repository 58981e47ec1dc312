// End-to-end tests of the dashboard in a real browser: Debian's chromium,
// driven by playwright-core, against real `quadtune serve` processes on
// loopback, with the real tuning engine and small objectives.
//
// Run: `npm ci && npm test` in this folder, after `cargo build --release`
// (or with QUADTUNE_BIN=…/target/test-release/quadtune after the tests' build).
// QUADTUNE_BIN overrides the binary, CHROMIUM the browser, and
// QUADTUNE_BROWSER_OUT where screenshots go (default runs/browser-tests/).
import { test, before, after } from 'node:test';
import assert from 'node:assert/strict';
import { spawn, execFileSync } from 'node:child_process';
import { createInterface } from 'node:readline';
import { get } from 'node:http';
import { mkdtempSync, mkdirSync, writeFileSync, rmSync, readFileSync } from 'node:fs';
import { tmpdir } from 'node:os';
import { join, resolve, dirname } from 'node:path';
import { fileURLToPath } from 'node:url';
import { chromium } from 'playwright-core';

const HERE = dirname(fileURLToPath(import.meta.url));
const ROOT = resolve(HERE, '..', '..');
const BIN = process.env.QUADTUNE_BIN || join(ROOT, 'target', 'release', 'quadtune');
const BROWSER = process.env.CHROMIUM || '/usr/bin/chromium';
const OUT = resolve(process.env.QUADTUNE_BROWSER_OUT || join(ROOT, 'runs', 'browser-tests'));
const TOKEN = 'browser-test-token-0123456789abcdef0123456789';
mkdirSync(OUT, { recursive: true });
const scratch = mkdtempSync(join(tmpdir(), 'quadtune-browser-'));
const timings = {};

// ------------------------------------------------------------------ servers

const servers = [];

/** Starts `quadtune serve` on a free loopback port; resolves to its base URL. */
async function startServer(name, extra = [], env = {}, niceness = 0) {
  const data = join(scratch, name);
  const args = ['serve', '--addr', '127.0.0.1:0', '--data', data, ...extra];
  const [cmd, argv] = niceness ? ['nice', ['-n', String(niceness), BIN, ...args]] : [BIN, args];
  const child = spawn(cmd, argv, {
    env: { ...process.env, ...env }, stdio: ['ignore', 'pipe', 'pipe'],
  });
  let stderr = '';
  child.stderr.on('data', (d) => { stderr += d; });
  servers.push(child);
  const line = await new Promise((res, rej) => {
    const rl = createInterface({ input: child.stdout });
    const timer = setTimeout(() => rej(new Error(name + ': no address in 30 s; stderr: ' + stderr)), 30000);
    rl.once('line', (l) => { clearTimeout(timer); res(l); });
    child.once('exit', (code) => rej(new Error(name + ' exited ' + code + ': ' + stderr)));
  });
  const m = /http:\/\/[0-9.:]+/.exec(line);
  assert.ok(m, 'address line: ' + line);
  return m[0];
}

async function apiCall(base, method, path, body, token) {
  const headers = {};
  if (body !== undefined) headers['content-type'] = 'application/json';
  if (token) headers.authorization = 'Bearer ' + token;
  const r = await fetch(base + path, { method, headers, body: body === undefined ? undefined : JSON.stringify(body) });
  const text = await r.text();
  let json = null;
  try { json = JSON.parse(text); } catch (_) { /* CSV, text */ }
  return { status: r.status, json, text, headers: r.headers };
}

async function waitFor(what, fn, ms = 120000, every = 100) {
  const end = Date.now() + ms;
  for (;;) {
    const v = await fn();
    if (v) return v;
    if (Date.now() > end) throw new Error('timed out waiting for ' + what);
    await new Promise((r) => setTimeout(r, every));
  }
}

const waitStatus = (base, id, statuses, token) => waitFor('job ' + id + ' in ' + statuses, async () => {
  const r = await apiCall(base, 'GET', '/v1/jobs/' + id, undefined, token);
  return statuses.includes(r.json.status) ? r.json : null;
});

/** A small inline objective: nominal for `duration` s, two fuzzy PID gains. */
function smallObjective(name, duration = 2) {
  return {
    name, description: 'browser test objective',
    scenarios: [{ name: 'nominal', seed: 0, duration, weight: 1 }],
    space: [
      { path: 'fpid.kp', axes: ['z'], low: 0.5, high: 50, scale: 'log' },
      { path: 'fpid.kd', axes: ['z'], low: 0.3, high: 40, scale: 'log' },
    ],
    optimizer: { name: 'cmaes', budget: 20, seed: 1 },
  };
}

// ------------------------------------------------------------------ browser

let browser;
const cspViolations = [];

async function newPage(viewport = { width: 1280, height: 900 }) {
  const page = await browser.newPage({ viewport, acceptDownloads: true });
  page.on('console', (msg) => {
    if (msg.type() === 'error' && /Content.Security.Policy/i.test(msg.text())) cspViolations.push(msg.text());
  });
  page.on('pageerror', (e) => cspViolations.push('page error: ' + e.message));
  return page;
}

async function shot(page, name, fullPage = true) {
  const path = join(OUT, name + '.png');
  await page.screenshot({ path, fullPage });
  return path;
}

let base; // the real engine, no token
let finishedJob; // submitted through the form in the first test

before(async () => {
  base = await startServer('real', ['--jobs', '1']);
  browser = await chromium.launchPersistentContext(join(scratch, 'profile'), {
    executablePath: BROWSER,
    headless: true,
    args: ['--headless', '--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run',
      '--disable-background-networking', '--disable-component-update', '--disable-sync'],
    viewport: { width: 1280, height: 900 },
    acceptDownloads: true,
  });
});

after(async () => {
  if (browser) await browser.close();
  for (const c of servers) c.kill('SIGKILL');
  writeFileSync(join(OUT, 'timings.json'), JSON.stringify(timings, null, 2) + '\n');
  console.log('browser timings: ' + JSON.stringify(timings));
  rmSync(scratch, { recursive: true, force: true });
});

// ------------------------------------------------------------------ tests

test('the page and its assets carry validators, a CSP and stay small', async () => {
  const page = await apiCall(base, 'GET', '/');
  assert.equal(page.status, 200);
  const csp = page.headers.get('content-security-policy');
  assert.match(csp, /script-src 'self'/);
  assert.doesNotMatch(csp, /unsafe-inline/);
  const files = ['/', ...[...page.text.matchAll(/(?:src|href)="(\/dashboard\/[^"]+)"/g)].map((m) => m[1])];
  assert.ok(files.length >= 5, files.join(' '));
  let total = 0;
  for (const f of files) {
    const r = await fetch(base + f, { headers: { 'accept-encoding': 'gzip' } });
    const etag = r.headers.get('etag');
    assert.ok(etag, f + ' has no ETag');
    total += (await r.arrayBuffer()).byteLength; // fetch decodes: the size uncompressed
    const again = await fetch(base + f, { headers: { 'if-none-match': etag } });
    assert.equal(again.status, 304, f + ' revalidates');
  }
  // The compressed bytes on the wire: node:http does not decode.
  let wire = 0;
  for (const f of files) {
    wire += await new Promise((res, rej) => {
      get(base + f, { headers: { 'accept-encoding': 'gzip' } }, (r) => {
        let n = 0;
        r.on('data', (d) => { n += d.length; });
        r.on('end', () => res(n));
      }).on('error', rej);
    });
  }
  timings.page_bytes_uncompressed = total;
  timings.page_bytes_gzip = wire;
  assert.ok(wire < 300 * 1024, 'compressed page ' + wire + ' bytes');
});

test('submit a job through the form and see it appear', async () => {
  const page = await newPage();
  await page.goto(base + '/#/new');
  await page.waitForSelector('#objective-description');
  assert.match(await page.textContent('#objective-description'), /24 parameters/);
  assert.ok(await page.locator('#objective-space tbody tr').count() >= 8, 'the search space is shown');
  await page.selectOption('#objective-name', 'paper');
  await page.fill('#budget', '100');
  await page.fill('#seed', '3');
  await page.selectOption('#optimizer', 'cmaes');
  await shot(page, '01-new-job-form');
  await page.click('#submit');
  await page.waitForURL(/#\/job\/[0-9a-f]{32}$/);
  const id = page.url().split('/').pop();
  const job = (await apiCall(base, 'GET', '/v1/jobs/' + id)).json;
  assert.equal(job.objective, 'paper');
  assert.equal(job.budget, 100);
  assert.equal(job.seed, 3);
  assert.equal(job.optimizer, 'cmaes');
  await page.goto(base + '/#/jobs');
  const row = page.locator(`#jobs-table tr[data-id="${id}"]`);
  await row.waitFor();
  assert.match(await row.textContent(), /paper/);
  // It updates without a reload: the row reaches succeeded on its own.
  await row.locator('[data-status="succeeded"]').waitFor({ timeout: 120000 });
  await shot(page, '02-jobs-list');
  finishedJob = id;
  await page.close();
});

test('a running job: the live plot holds every evaluation, those made before the page opened too; progress and plot move within 500 ms of each event; cancel', async () => {
  // Long enough to watch (several seconds), cancelled before it ends.
  // Random search: it never converges, so it runs until cancelled.
  const sub = await apiCall(base, 'POST', '/v1/jobs', { objective: smallObjective('live', 4), budget: 100000, seed: 2, optimizer: 'random' });
  assert.equal(sub.status, 202, sub.text);
  const id = sub.json.id;
  await waitStatus(base, id, ['running']);
  // Opened once the job has made evaluations, which the page did not see.
  const atOpen = await waitFor('evaluations before the page opens', async () => {
    const n = (await apiCall(base, 'GET', '/v1/jobs/' + id)).json.progress.evaluations;
    return n >= 20 ? n : null;
  }, 60000);
  const page = await newPage();
  await page.goto(base + '/#/job/' + id);
  await page.waitForSelector('#progress-evals');
  // Those evaluations are points of the live plot too, from the first on:
  // the plot catches up with the counter, from before the page opened.
  const caughtUp = await waitFor('the live plot to hold every evaluation', () => page.evaluate(() => {
    const el = document.querySelector('#live-chart');
    const shown = Number(document.querySelector('#progress-evals').textContent.split(' / ')[0]);
    return el.dataset.first === '1' && Number(el.dataset.evaluations || 0) === shown ? shown : null;
  }), 15000);
  assert.ok(caughtUp >= atOpen, `caught up at ${caughtUp}, opened at ${atOpen}`);
  // The page's side: when each new evaluation count reached the DOM.
  await page.evaluate(() => {
    window.__seen = [];
    const el = document.querySelector('#progress-evals');
    new MutationObserver(() => {
      window.__seen.push({ text: el.textContent, t: Date.now() });
    }).observe(el, { childList: true, characterData: true, subtree: true });
  });
  // The server's side: a second subscriber, timing when each event was sent
  // (loopback: received within a fraction of a millisecond).
  const sent = [];
  const ctl = new AbortController();
  const reader = (async () => {
    const r = await fetch(base + '/v1/jobs/' + id + '/events', { signal: ctl.signal });
    const dec = new TextDecoder();
    let buf = '';
    for await (const chunk of r.body) {
      buf += dec.decode(chunk, { stream: true });
      let i;
      while ((i = buf.indexOf('\n\n')) >= 0) {
        const block = buf.slice(0, i);
        buf = buf.slice(i + 2);
        const t = Date.now();
        if (/^event: progress/m.test(block)) {
          const d = JSON.parse(/^data: (.*)$/m.exec(block)[1]);
          sent.push({ text: d.evaluations + ' / ' + d.budget, t });
        }
      }
    }
  })().catch(() => {});
  // The plot and the counter are read in one turn of the page's event loop,
  // so no event can land between the two.
  const plotted = () => page.evaluate(() => ({
    points: Number(document.querySelector('#live-chart').dataset.evaluations || 0),
    evaluations: Number(document.querySelector('#progress-evals').textContent.split(' / ')[0]),
  }));
  const before = await plotted();
  await page.waitForTimeout(3000);
  const after = await plotted();
  const seen = await page.evaluate(() => window.__seen);
  ctl.abort();
  await reader;
  assert.ok(seen.length >= 5, 'progress shown ' + seen.length + ' times in 3 s');
  assert.ok(after.points > before.points + 3, `the plot gained points: ${before.points} → ${after.points}`);
  // Every evaluation made while the page watched is a point of its own.
  assert.equal(after.points - before.points, after.evaluations - before.evaluations,
    `evaluations ${before.evaluations} → ${after.evaluations}, points ${before.points} → ${after.points}`);
  const lat = [];
  for (const s of sent) {
    const shown = seen.find((v) => v.text === s.text);
    if (shown) lat.push(shown.t - s.t);
  }
  assert.ok(lat.length >= 5, 'matched ' + lat.length + ' events');
  lat.sort((a, b) => a - b);
  timings.sse_events_matched = lat.length;
  timings.sse_to_dom_ms_median = lat[Math.floor(lat.length / 2)];
  timings.sse_to_dom_ms_max = lat[lat.length - 1];
  assert.ok(lat[lat.length - 1] < 500, 'slowest event shown ' + lat[lat.length - 1] + ' ms after it was sent');
  await shot(page, '03-running-job');

  await page.click('#cancel');
  await page.locator('[data-status="cancelled"]').first().waitFor({ timeout: 30000 });
  const j = await waitStatus(base, id, ['cancelled']);
  assert.equal(j.status, 'cancelled');
  await shot(page, '04-cancelled-job');
  await page.close();
});

test('a finished job: its tuned tables show the numbers of GET /v1/jobs/{id}/result', async () => {
  assert.ok(finishedJob, 'the form test made a job');
  const result = (await apiCall(base, 'GET', '/v1/jobs/' + finishedJob + '/result')).json;
  const page = await newPage();
  await page.goto(base + '/#/job/' + finishedJob);
  await page.waitForSelector('#table-4 tbody tr');
  await page.waitForSelector('#convergence-chart .u-over');
  await page.waitForSelector('#figures img');
  const cells = await page.$$eval('table.gains tr[data-path]', (rows) => rows.map((r) => ({
    path: r.dataset.path,
    tuned: r.querySelector('td.tuned').dataset.value,
    shown: r.querySelector('td.tuned').textContent,
    start: r.querySelector('td.start').dataset.value,
  })));
  const table4 = cells.filter((c) => /^fpid\.(kp|ki|kd|ku)\[/.test(c.path));
  const table6 = cells.filter((c) => /^attitude\.(eps|phi_up|phi_down|alpha)\[/.test(c.path));
  assert.equal(table4.length, 12);
  assert.equal(table6.length, 12);
  let changed = 0;
  for (const c of cells) {
    const m = /^(\w+)\.(\w+)(?:\[(\d)\])?$/.exec(c.path);
    const v = result.gains[m[1]][m[2]];
    const want = m[3] === undefined ? v : v[Number(m[3])];
    const sv = result.baseline_gains[m[1]][m[2]];
    const wantStart = m[3] === undefined ? sv : sv[Number(m[3])];
    assert.equal(Number(c.tuned), want, c.path);
    assert.equal(Number(c.start), wantStart, c.path + ' start');
    const shown = Number(c.shown);
    assert.ok(Math.abs(shown - want) <= 5e-6 * Math.abs(want), `${c.path}: shows ${c.shown} for ${want}`);
    if (want !== wantStart) changed += 1;
  }
  assert.ok(changed > 0, 'some gain was tuned');
  // Per-scenario metrics before and after, for each of the paper's scenarios.
  const scen = await page.$$eval('table.metrics', (t) => t.map((x) => x.dataset.scenario));
  assert.deepEqual(scen, result.scenarios.map((s) => s.name || s.after.scenario));
  assert.match(await page.textContent('#reproduce'), /^quadtune tune paper --optimizer cmaes --budget 100 --seed 3$/);
  assert.match(await page.textContent('#result-best'), /e-|\d/);
  // This run's best (paper, 100 evaluations, seed 3) fails validation and an
  // earlier incumbent is offered: the page names every rejected candidate.
  const rejected = result.validation.rejected || [];
  assert.ok(rejected.length > 0 && result.validation.passed, 'this job offers an earlier incumbent');
  assert.match(await page.textContent('#validation-rejected'),
    new RegExp("not the optimiser's best: .*the optimiser's best \\(evaluation " + rejected[0].evaluation + ','));
  const shownRejected = await page.$$eval('#validation-rejected-table tbody tr', (rows) => rows.map((r) => Number(r.dataset.evaluation)));
  assert.deepEqual(shownRejected, rejected.map((r) => r.evaluation));
  await shot(page, '05-finished-job');
  // The README's picture: the top of the page at a laptop's width.
  await page.setViewportSize({ width: 1100, height: 1500 });
  await page.waitForTimeout(300);
  await shot(page, 'readme-dashboard', false);
  // And at a phone's width nothing needs a horizontal scroll of the page itself.
  await page.setViewportSize({ width: 390, height: 844 });
  await page.waitForTimeout(300);
  const overflow = await page.evaluate(() => document.documentElement.scrollWidth - document.documentElement.clientWidth);
  assert.ok(overflow <= 1, 'page wider than a phone by ' + overflow + ' px');
  await shot(page, '06-finished-job-phone', false);
  // Leaving the page frees its charts and its figures' object URLs.
  assert.ok(await page.evaluate(() => charts.size > 0 && figureUrls.size > 0), 'charts and figures were shown');
  await page.evaluate(() => { location.hash = '#/jobs'; });
  await page.waitForSelector('#jobs-table');
  assert.deepEqual(await page.evaluate(() => [charts.size, figureUrls.size, document.querySelectorAll('.uplot').length]), [0, 0, 0]);
  await page.close();
});

test('the live plot never draws a best cost below what was reached by then', async () => {
  const page = await newPage();
  await page.goto(base + '/#/jobs');
  await page.waitForSelector('#jobs-table');
  // A status event (or a re-read) says the best is 0.1 after 30 evaluations;
  // the next progress event lists evaluations 11 to 20, each above 0.8, then
  // 21 to 40, with 0.1 at 25; then a re-read with nothing listed.
  const pts = await page.evaluate(() => {
    const s = liveSeries();
    s.add([], 30, 0.1);
    s.add(Array.from({ length: 10 }, (_, i) => [11 + i, 0.8 + i / 100]), 20, 0.8);
    s.add(Array.from({ length: 20 }, (_, i) => [21 + i, 21 + i === 25 ? 0.1 : 0.9]), 40, 0.1);
    s.add([], 60, 0.05);
    s.add([[61, 0.7]], 61, 0.05);
    return s.pts;
  });
  const [ns, costs, best] = pts;
  assert.deepEqual(ns, [...Array.from({ length: 30 }, (_, i) => 11 + i), 60, 61]);
  // Evaluations 11 to 24: the best of those shown, never the later 0.1.
  for (let i = 0; i < 14; i += 1) {
    const want = Math.min(...costs.slice(0, i + 1));
    assert.equal(best[i], want, 'evaluation ' + ns[i]);
  }
  assert.equal(best[ns.indexOf(25)], 0.1);
  // After a count the server reported, its best holds even unseen.
  assert.equal(costs[ns.indexOf(60)], null);
  assert.equal(best[ns.indexOf(60)], 0.05);
  assert.equal(best[ns.indexOf(61)], 0.05);
  await page.close();
});

test('a trade-off job shows its Pareto front; a picked point shows its gains', async () => {
  const objective = Object.assign(smallObjective('front', 2), {
    objectives: [{ metric: 'ise_pos' }, { metric: 'tv_att' }],
    optimizer: { name: 'nsga2', budget: 60, seed: 2 },
  });
  objective.space.push({ path: 'attitude.eps', axes: ['phi'], low: 0.001, high: 0.5, scale: 'linear' });
  const sub = await apiCall(base, 'POST', '/v1/jobs', { objective });
  assert.equal(sub.status, 202, sub.text);
  await waitStatus(base, sub.json.id, ['succeeded']);
  const front = (await apiCall(base, 'GET', '/v1/jobs/' + sub.json.id + '/pareto')).json;
  assert.ok(front.points.length >= 2, 'a front of ' + front.points.length);
  const page = await newPage();
  await page.goto(base + '/#/job/' + sub.json.id);
  await page.waitForSelector('#pareto-table tbody tr');
  await page.waitForSelector('#pareto-chart .u-over');
  const rows = await page.$$eval('#pareto-table tbody tr', (r) => r.map((x) => Number(x.dataset.index)));
  assert.deepEqual([...rows].sort((a, b) => a - b), front.points.map((_, i) => i));
  // The table lists each point's objectives as the API has them.
  const first = rows[0];
  const shown = await page.$$eval('#pareto-table tbody tr:first-child td.num', (t) => t.slice(1).map((x) => Number(x.textContent)));
  front.points[first].objectives.forEach((v, k) => {
    assert.ok(Math.abs(shown[k] - v) <= 5e-4 * Math.abs(v), `objective ${k}: ${shown[k]} for ${v}`);
  });
  const knee = await page.textContent('#pareto-table tbody tr[data-index="' + front.knee + '"] td');
  assert.match(knee, /knee/);
  // Picking a point shows its gains, with the point's own fpid.kp[z].
  await page.click('#pareto-table tbody tr:first-child button');
  await page.waitForSelector('#pareto-picked table.gains');
  const kpz = await page.$eval('#pareto-picked tr[data-path="fpid.kp[2]"] td.tuned', (td) => Number(td.dataset.value));
  assert.equal(kpz, front.points[first].gains.fpid.kp[2]);
  await shot(page, '05b-pareto-front');
  // Beside a single-cost job in the compare view, the front is labelled
  // by its own job's column (2), not by its rank among the fronts (1).
  assert.ok(finishedJob, 'the form test made a job');
  await page.goto(base + '/#/compare/' + finishedJob + ',' + sub.json.id);
  await page.waitForSelector('#compare-fronts .u-over');
  const legend = await page.$$eval('#compare-fronts .u-legend .u-label', (l) => l.map((x) => x.textContent));
  assert.ok(legend.includes('2: ' + sub.json.id.slice(0, 8) + ' front'), JSON.stringify(legend));
  await page.close();
});

test('download the C header and compile it with gcc', async () => {
  const page = await newPage();
  await page.goto(base + '/#/job/' + finishedJob);
  await page.waitForSelector('button[data-format="c"]');
  const failed = (await apiCall(base, 'GET', '/v1/jobs/' + finishedJob + '/result')).json.validation.passed === false;
  // Gains that failed validation: the page warns, asks before a firmware
  // download, and a refusal downloads nothing.
  assert.equal(await page.isVisible('#download-warning'), failed);
  const dialogs = [];
  if (failed) {
    page.once('dialog', (d) => { dialogs.push(d.message()); d.dismiss(); });
    let downloaded = false;
    page.once('download', () => { downloaded = true; });
    await page.click('button[data-format="c"]');
    await page.waitForTimeout(500);
    assert.equal(downloaded, false, 'a dismissed confirmation downloads nothing');
    page.once('dialog', (d) => { dialogs.push(d.message()); d.accept(); });
  }
  const [dl] = await Promise.all([page.waitForEvent('download'), page.click('button[data-format="c"]')]);
  assert.equal(dialogs.length, failed ? 2 : 0);
  if (failed) assert.match(dialogs[0], /FAILED validation/);
  const file = join(scratch, dl.suggestedFilename());
  await dl.saveAs(file);
  assert.match(dl.suggestedFilename(), /\.h$/);
  const text = readFileSync(file, 'utf8');
  assert.match(text, /QT_FPID_KP/);
  execFileSync('gcc', ['-std=c99', '-Wall', '-Wextra', '-Werror', '-x', 'c', '-fsyntax-only', file]);
  const result = (await apiCall(base, 'GET', '/v1/jobs/' + finishedJob + '/result')).json;
  // The header holds the tuned kP of z with every digit.
  const kpz = result.gains.fpid.kp[2];
  const m = /QT_FPID_KP\[3\][^=]*=\s*\{([^}]*)\}/.exec(text);
  assert.ok(m, 'QT_FPID_KP initialiser');
  assert.equal(Number(m[1].split(',')[2].replace(/\/\*.*\*\//, '')), kpz);
  await page.close();
});

test('a bad objective gets the error next to the objective field', async () => {
  const page = await newPage();
  await page.goto(base + '/#/new');
  await page.check('#source-inline');
  // Not JSON at all: said by the page before anything is sent.
  await page.fill('#objective-text', '{"name": ');
  await page.click('#submit');
  await page.waitForSelector('#err-objective:not(:empty)');
  assert.match(await page.textContent('#err-objective'), /not valid JSON/);
  // Well-formed but refused by the API (inverted bounds): the API's field.
  const bad = smallObjective('bad');
  bad.space[0].low = 60;
  await page.fill('#objective-text', JSON.stringify(bad, null, 2));
  await page.click('#submit');
  await page.waitForFunction(() => /objective\.space\[0\]\.low/.test(document.querySelector('#err-objective').textContent));
  assert.equal(await page.getAttribute('#objective-text', 'aria-invalid'), 'true');
  await shot(page, '07-bad-objective', false);
  // A budget the API refuses lands next to the budget.
  await page.fill('#objective-text', JSON.stringify(smallObjective('ok'), null, 2));
  await page.fill('#budget', '1000000');
  await page.click('#submit');
  await page.waitForSelector('#err-budget:not(:empty)');
  assert.match(await page.textContent('#err-budget'), /^budget: .*limit/);
  assert.equal(await page.textContent('#err-objective'), '');
  await shot(page, '07-bad-budget', false);
  await page.close();
});

test('log in with a token: asked once, sent as a header, never in a URL or a cookie', async () => {
  const tokenFile = join(scratch, 'token.txt');
  writeFileSync(tokenFile, TOKEN + '\n', { mode: 0o600 });
  const secured = await startServer('secured', ['--token-file', tokenFile]);
  const page = await newPage();
  const requests = [];
  page.on('request', (r) => requests.push({ url: r.url(), auth: r.headers().authorization }));
  await page.goto(secured + '/');
  await page.waitForSelector('#login[open]');
  await page.fill('#login-token', 'wrong');
  await page.click('#login-submit');
  await page.waitForSelector('#login-error:not(:empty)');
  assert.match(await page.textContent('#login-error'), /refused/);
  await shot(page, '08-token-login', false);
  await page.fill('#login-token', TOKEN);
  await page.click('#login-submit');
  await page.waitForSelector('#jobs-table[data-count="0"]');
  // Moving around does not ask again.
  await page.goto(secured + '/#/new');
  await page.waitForSelector('#objective-description');
  assert.equal(await page.locator('#login[open]').count(), 0);
  assert.ok(requests.every((r) => !r.url.includes(TOKEN)), 'the token is in no URL');
  assert.ok(requests.some((r) => r.url.includes('/v1/jobs') && r.auth === 'Bearer ' + TOKEN), 'sent as a header');
  assert.equal(await page.evaluate(() => document.cookie), '');
  assert.equal((await browser.cookies()).length, 0);
  await page.close();
});

test('a list of 1 000 jobs renders in under 1 s', async () => {
  // The real engine runs one job at a time: a first, endless one (random
  // search, cancelled at the end) holds the other 999 in the queue. It runs
  // on one thread at the lowest priority, so the browser keeps a core.
  const fake = await startServer('list', ['--max-queue', '2000', '--jobs', '1'], { RAYON_NUM_THREADS: '1' }, 19);
  const body = (i) => ({ objective: smallObjective('list-' + (i % 7), 1), budget: i ? 50 : 100000, seed: i, optimizer: 'random' });
  const first = await apiCall(fake, 'POST', '/v1/jobs', body(0));
  assert.equal(first.status, 202, first.text);
  await waitStatus(fake, first.json.id, ['running']);
  const n = 1000;
  let next = 1;
  await Promise.all(Array.from({ length: 8 }, async () => {
    while (next < n) {
      const i = next++;
      const r = await apiCall(fake, 'POST', '/v1/jobs', body(i));
      assert.equal(r.status, 202, r.text);
    }
  }));
  const page = await newPage();
  await page.goto(fake + '/#/new');
  await page.waitForSelector('#objective-name');
  // From the click (the hash change) until the next frame after the whole
  // table is in the document: the fetches of 10 pages, the DOM, layout, paint.
  // Three times, the median: the machine is shared.
  const runs = [];
  for (let k = 0; k < 3; k++) {
    runs.push(await page.evaluate(() => new Promise((res) => {
      const t0 = performance.now();
      location.hash = '#/jobs';
      const check = () => {
        const t = document.querySelector('#jobs-table');
        if (t && t.dataset.count === '1000' && t.tBodies[0].rows.length === 1000) {
          requestAnimationFrame(() => res(performance.now() - t0));
        } else requestAnimationFrame(check);
      };
      check();
    })));
    if (k < 2) {
      await page.evaluate(() => { location.hash = '#/new'; });
      await page.waitForSelector('#objective-name');
    }
  }
  const sorted = [...runs].sort((x, y) => x - y);
  const ms = sorted[1];
  timings.list_1000_jobs_ms_runs = runs.map(Math.round);
  timings.list_1000_jobs_ms_median = Math.round(ms);
  await shot(page, '09-1000-jobs', false);
  assert.ok(ms < 1000, '1 000 jobs took ' + runs.map(Math.round).join(', ') + ' ms (median ' + Math.round(ms) + ')');
  // The filter narrows it down.
  await page.selectOption('#status-filter', 'running');
  await page.waitForSelector('#jobs-table[data-count="1"]');
  await page.close();
  await apiCall(fake, 'POST', '/v1/jobs/' + first.json.id + '/cancel');
});

test('compare two finished jobs', async () => {
  const a = await apiCall(base, 'POST', '/v1/jobs', { objective: smallObjective('cmp'), budget: 30, seed: 1 });
  const b = await apiCall(base, 'POST', '/v1/jobs', { objective: smallObjective('cmp'), budget: 30, seed: 2, optimizer: 'random' });
  await waitStatus(base, a.json.id, ['succeeded']);
  await waitStatus(base, b.json.id, ['succeeded']);
  const page = await newPage();
  await page.goto(base + '/#/jobs?status=succeeded');
  for (const id of [a.json.id, b.json.id]) await page.check(`#jobs-table tr[data-id="${id}"] input[type=checkbox]`);
  await page.click('#compare');
  await page.waitForSelector('#compare-chart .u-over');
  const heads = await page.$$eval('#compare-summary thead th', (t) => t.map((x) => x.textContent));
  assert.ok(heads.some((t) => t.includes(a.json.id.slice(0, 8))) && heads.some((t) => t.includes(b.json.id.slice(0, 8))));
  const ra = (await apiCall(base, 'GET', '/v1/jobs/' + a.json.id + '/result')).json;
  const best = await page.$$eval('#compare-summary tbody tr', (rows) => rows.find((r) => r.cells[0].textContent === 'best cost').textContent);
  assert.ok(best.includes(String(Number(ra.best_cost.toPrecision(6))).replace(/e-0?/, 'e-')) || best.includes(ra.best_cost.toExponential(5).replace(/\.?0+e/, 'e')), best);
  await shot(page, '10-compare');
  await page.close();
});

test('delete a finished job from its page: asked first, then gone from the list and the server', async () => {
  const { json } = await apiCall(base, 'POST', '/v1/jobs', { objective: smallObjective('del'), budget: 5, seed: 4 });
  const id = json.id;
  await waitStatus(base, id, ['succeeded']);
  const page = await newPage();
  const asked = [];
  let answer = false;
  page.on('dialog', (d) => { asked.push(d.message()); return answer ? d.accept() : d.dismiss(); });
  await page.goto(base + '/#/job/' + id);
  await page.waitForSelector('#table-4 tbody tr');
  await page.click('#delete-job');
  await waitFor('the confirmation', () => asked.length === 1, 5000, 20);
  assert.match(asked[0], new RegExp('^Delete job ' + id.slice(0, 8) + ' \\(succeeded, del\\)\\?'));
  // Dismissed: nothing happens.
  await page.waitForTimeout(300);
  assert.equal((await apiCall(base, 'GET', '/v1/jobs/' + id)).status, 200);
  assert.ok(page.url().endsWith('#/job/' + id));
  answer = true;
  await page.click('#delete-job');
  await page.waitForURL(/#\/jobs$/);
  await page.waitForSelector('#jobs-table:not([data-count=""])');
  assert.equal(await page.$(`#jobs-table tr[data-id="${id}"]`), null, 'the row is gone');
  assert.ok(await page.$('#jobs-table tbody tr[data-id]'), 'other jobs are listed');
  assert.equal((await apiCall(base, 'GET', '/v1/jobs/' + id)).status, 404);
  assert.equal(asked.length, 2);
  await shot(page, '11-after-delete');
  // A job that has not finished offers no delete.
  const busy = await apiCall(base, 'POST', '/v1/jobs', { objective: smallObjective('busy', 5), budget: 100000, seed: 5 });
  await page.goto(base + '/#/job/' + busy.json.id);
  await page.waitForSelector('#cancel');
  assert.equal(await page.$('#delete-job'), null);
  await apiCall(base, 'POST', '/v1/jobs/' + busy.json.id + '/cancel');
  await waitStatus(base, busy.json.id, ['cancelled']);
  await page.waitForSelector('#delete-job');
  await page.close();
});

test('a submission that answers after the user left the form does not pull them back', async () => {
  const page = await newPage();
  // The POST is held until the user has moved on to the list.
  let release;
  const held = new Promise((r) => { release = r; });
  let posted = null;
  await page.route('**/v1/jobs', async (route) => {
    if (route.request().method() !== 'POST') return route.continue();
    await held;
    const r = await route.fetch();
    posted = await r.json();
    await route.fulfill({ response: r });
  });
  await page.goto(base + '/#/new');
  await page.waitForSelector('#objective-description');
  await page.selectOption('#objective-name', 'paper');
  await page.fill('#budget', '5');
  await page.click('#submit');
  // In the same document, so the submission stays on its way: to the
  // list, and back to a new, empty form.
  await page.evaluate(() => { location.hash = '#/jobs'; });
  await page.waitForSelector('#jobs-table');
  await page.evaluate(() => { location.hash = '#/new'; });
  await page.waitForSelector('#objective-description');
  release();
  await waitFor('the submission', () => posted !== null, 10000, 20);
  await page.waitForTimeout(300);
  assert.ok(page.url().endsWith('#/new'), 'still on the new form: ' + page.url());
  assert.match(posted.id, /^[0-9a-f]{32}$/, 'the job was submitted all the same');
  await page.unroute('**/v1/jobs');
  await page.close();
});

test('keyboard alone: reach the form, submit, and land on the job', async () => {
  const page = await newPage();
  await page.goto(base + '/#/jobs');
  await page.waitForSelector('#jobs-table');
  // Tab from the top of the page to the "New job" link.
  let found = false;
  for (let i = 0; i < 10 && !found; i++) {
    await page.keyboard.press('Tab');
    found = await page.evaluate(() => document.activeElement && document.activeElement.textContent === 'New job' && document.activeElement.dataset.nav === 'new');
  }
  assert.ok(found, 'the New job link is reachable by Tab');
  await page.keyboard.press('Enter');
  await page.waitForSelector('#objective-description');
  await page.focus('#source-inline');
  await page.keyboard.press('Space');
  await page.focus('#objective-text');
  await page.keyboard.insertText(JSON.stringify(smallObjective('keys')));
  await page.focus('#budget');
  await page.keyboard.type('5');
  await page.keyboard.press('Enter');
  await page.waitForURL(/#\/job\/[0-9a-f]{32}$/);
  await page.close();
});

test('no Content-Security-Policy violation or script error on any page', () => {
  assert.deepEqual(cspViolations, []);
});
