// The dashboard in a real headless browser: Debian's /usr/bin/chromium driven
// by playwright-core (which never downloads a browser of its own).
//
//   node tests/dashboard.e2e.mjs URL SCREENSHOT_PATH [--standalone] [--scenario=token|fault]
//
// Normally run by tests/dashboard.rs, the referee: each step prints one JSON
// line on stdout ({"step": …}) and, where the referee must check the daemon
// through its API or restart it, waits for a line "ok" on stdin (anything
// else fails the step). --standalone (or a terminal on stdin) runs the page
// checks alone against any daemon with a sim plant, without the restart.
// --scenario=token checks the token handling instead, against a daemon whose
// token is in SMAGRIP_E2E_TOKEN. --scenario=fault checks the fault banner: the
// referee latches a real fault (an emulated MCU's thermistor opens) and later
// repairs it. --scenario=springs checks a two-spring gripper (`left`, `right`): a trace
// per spring, each spring's own setpoint controls, the all-springs setpoint. Diagnostics go
// to stderr. Exit code 0 = every step passed.

import { chromium } from 'playwright-core';
import { mkdtemp, mkdir, rm } from 'node:fs/promises';
import { tmpdir } from 'node:os';
import { dirname, join } from 'node:path';
import { createInterface } from 'node:readline';

const CHROMIUM = process.env.SMAGRIP_CHROMIUM ?? '/usr/bin/chromium';
const ARGS = [
  '--headless',
  '--no-sandbox',
  '--disable-gpu',
  '--disable-quic',
  '--disable-background-networking',
  '--disable-component-update',
  '--no-first-run',
  '--disable-sync',
];

const [url, screenshot] = process.argv.slice(2).filter((a) => !a.startsWith('--'));
const standalone = process.argv.includes('--standalone') || process.stdin.isTTY;
const scenario = process.argv.find((a) => a.startsWith('--scenario='))?.slice('--scenario='.length) ?? 'main';
if (!url || !screenshot) {
  console.error('usage: node tests/dashboard.e2e.mjs URL SCREENSHOT_PATH [--standalone]');
  process.exit(2);
}

const log = (...a) => console.error('[e2e]', ...a);
const emit = (step, data = {}) => console.log(JSON.stringify({ step, ...data }));

// The referee's answers, one line each.
const lines = [];
const waiters = [];
let stdinClosed = false;
let rl;
if (!standalone) {
  rl = createInterface({ input: process.stdin });
  rl.on('line', (l) => (waiters.length ? waiters.shift()(l) : lines.push(l)));
  rl.on('close', () => {
    stdinClosed = true;
    while (waiters.length) waiters.shift()(null);
  });
}
async function referee(step, data) {
  emit(step, data);
  if (standalone) return;
  const answer = lines.length ? lines.shift() : stdinClosed ? null : await new Promise((r) => waiters.push(r));
  if (answer !== 'ok') throw new Error(`referee rejected step ${step}: ${answer ?? 'stdin closed'}`);
}

async function waitFor(page, what, fn, arg, timeoutMs = 60_000) {
  const start = Date.now();
  for (;;) {
    const v = await page.evaluate(fn, arg);
    if (v) return v;
    if (Date.now() - start > timeoutMs) {
      const debug = await page.evaluate(() => {
        const d = window.__smagrip;
        return d && { conn: d.conn, samples: d.samples, connects: d.connects, chartPoints: d.chartPoints, last: d.lastSample, jobs: d.jobs.map((j) => [j.id, j.state]) };
      });
      throw new Error(`timed out after ${timeoutMs / 1000} s waiting for ${what}; page: ${JSON.stringify(debug)}`);
    }
    await new Promise((r) => setTimeout(r, 100));
  }
}

async function mainScenario(page, fail) {
  // 1. The chart fills from the history and then from the live feed.
  await page.goto(url, { waitUntil: 'load' });
  await waitFor(page, 'the live feed', () => window.__smagrip?.conn === 'live');
  const s0 = await page.evaluate(() => window.__smagrip.samples);
  await waitFor(page, '20 more live samples', (n) => window.__smagrip.samples >= n + 20, s0);
  const live = await page.evaluate(() => ({
    samples: window.__smagrip.samples,
    chartPoints: window.__smagrip.chartPoints,
    canvas: !!document.querySelector('#chart canvas'),
    conn: document.getElementById('conn-text').textContent,
    objects: document.querySelectorAll('#job-object option').length,
  }));
  if (!live.canvas || live.chartPoints < 20) throw new Error(`no chart: ${JSON.stringify(live)}`);
  if (live.objects < 1) throw new Error('the grasp form lists no objects');
  fail();
  emit('live', live);

  // 2. A preset click sets the setpoint; the referee watches the spring move.
  await page.click('#presets button[data-preset="50"]');
  await waitFor(page, 'the setpoint in the samples', () => window.__smagrip.lastSample?.setpoint_c === 50);
  await referee('setpoint', { temp_c: 50 });
  await waitFor(page, 'the chart near 50 °C', () => {
    const c = window.__smagrip.columns();
    const t = c.temp.filter((v) => v !== null);
    return t.length && Math.abs(t[t.length - 1] - 50) < 1.5 && Math.min(...t) < 40;
  });
  const shown = await page.textContent('#st-setpoint');
  if (!shown.includes('50.0')) throw new Error(`the state panel shows setpoint ${shown}`);

  // 3. A grasp job from the form completes and the job list says so.
  await page.selectOption('#job-object', 'grape');
  await page.fill('#job-hold', '20');
  await page.click('#job-form button[type="submit"]');
  const jobId = await waitFor(
    page,
    'the job to succeed in the job list',
    () => document.querySelector('#jobs tr[data-state="succeeded"]')?.getAttribute('data-job'),
    undefined,
    90_000,
  );
  await referee('job', { id: Number(jobId) });
  fail();

  // 3b. An identification experiment (PUT …/experiment, as examples/run_experiment.py sends it):
  // the state panel names its step, and an open-loop hold shows as such, not as idle.
  const put = await page.evaluate(async () => {
    const r = await fetch('/api/v1/springs/default/experiment', {
      method: 'PUT',
      headers: { 'content-type': 'application/json' },
      body: JSON.stringify({ step: [{ setpoint_c: 45, duration_s: 40 }, { duty_pct: 0, duration_s: 40 }] }),
    });
    return r.status;
  });
  if (put !== 202) throw new Error(`PUT experiment answered ${put}`);
  await waitFor(page, "the experiment's first step in the state panel", () => document.getElementById('st-state').textContent === 'experiment 1/2');
  await waitFor(
    page,
    'its open-loop step',
    () => document.getElementById('st-state').textContent === 'experiment 2/2' && document.getElementById('st-setpoint').textContent === 'open loop',
  );
  await waitFor(page, 'its end', () => !document.getElementById('st-state').textContent.startsWith('experiment'));
  fail();

  // 4. Recent runs, with a CSV that is the canonical recording.
  await page.evaluate(() => new Promise((r) => setTimeout(r, 1500)));
  const href = await waitFor(page, 'a run with a CSV link', () => document.querySelector('#runs a[download]')?.getAttribute('href'), undefined, 30_000);
  const csvHead = await page.evaluate(async (h) => (await (await fetch(h)).text()).split('\n')[0], href);
  if (!csvHead.startsWith('t_s,setpoint_c,action,duty_pct,fan,temp_c')) throw new Error(`${href}: ${csvHead}`);
  emit('runs', { href, header: csvHead });

  await mkdir(dirname(screenshot), { recursive: true });
  await page.screenshot({ path: screenshot, fullPage: true });
  emit('screenshot', { path: screenshot });

  // 4b. A phone (390 px wide): nothing wider than the screen, the lists still there.
  await page.setViewportSize({ width: 390, height: 844 });
  await page.evaluate(() => new Promise((r) => requestAnimationFrame(() => setTimeout(r, 300))));
  const narrow = await page.evaluate(() => ({
    viewport: window.innerWidth,
    page: document.documentElement.scrollWidth,
    widest: Math.max(...[...document.querySelectorAll('body *')].map((e) => e.getBoundingClientRect().right)),
    jobs: document.querySelectorAll('#jobs tr').length,
    runs: document.querySelectorAll('#runs tr').length,
  }));
  if (narrow.page > narrow.viewport || narrow.widest > narrow.viewport + 0.5) {
    throw new Error(`sideways overflow at 390 px: ${JSON.stringify(narrow)}`);
  }
  await page.screenshot({ path: screenshot.replace(/\.png$/, '-390.png'), fullPage: true });
  emit('narrow', narrow);
  await page.setViewportSize({ width: 1280, height: 1000 });

  // 5. The daemon restarts behind the page: it reconnects by itself.
  if (!standalone) {
    const before = await page.evaluate(() => ({ connects: window.__smagrip.connects, t: window.__smagrip.lastSample.t_s }));
    await referee('restart', before);
    const restarted = Date.now();
    await waitFor(
      page,
      'a reconnect to the new daemon',
      (b) => window.__smagrip.conn === 'live' && window.__smagrip.connects > b.connects,
      before,
      60_000,
    );
    const reconnectS = (Date.now() - restarted) / 1000;
    const s1 = await page.evaluate(() => window.__smagrip.samples);
    await waitFor(page, 'samples from the new daemon', (n) => window.__smagrip.samples >= n + 10, s1);
    const after = await page.evaluate(() => ({
      connects: window.__smagrip.connects,
      t: window.__smagrip.lastSample.t_s,
      conn: document.getElementById('conn-text').textContent,
    }));
    // The referee checks that the new daemon counts this page as its WebSocket client.
    await referee('reconnected', { ...after, reconnect_s: reconnectS });
    await page.screenshot({ path: screenshot.replace(/\.png$/, '-reconnected.png'), fullPage: true });
  }
}
// Reads are open, so the page loads and shows the state without the token;
// the live feed and the controls need it, from the field or from ?token=.
async function tokenScenario(page, base) {
  const token = process.env.SMAGRIP_E2E_TOKEN;
  if (!token) throw new Error('--scenario=token needs SMAGRIP_E2E_TOKEN');
  await page.goto(base, { waitUntil: 'load' });
  await waitFor(page, 'the page to say a token is needed', () => window.__smagrip?.conn === 'unauthorized');
  await waitFor(page, 'the state without a token', () => document.getElementById('st-plant').textContent.includes('sim'));
  const notice = await page.textContent('#notice');
  if (!/token/i.test(notice)) throw new Error(`notice: ${notice}`);
  await mkdir(dirname(screenshot), { recursive: true });
  await page.screenshot({ path: screenshot, fullPage: true });
  emit('unauthorized', { notice });

  await page.fill('#token', token);
  await page.click('#token-form button[type="submit"]');
  await waitFor(page, 'the live feed with the token', () => window.__smagrip.conn === 'live');
  await page.click('#presets button[data-preset="40"]');
  await waitFor(page, 'the setpoint in the samples', () => window.__smagrip.lastSample?.setpoint_c === 40);
  await referee('setpoint', { temp_c: 40 });

  // Kept in this browser: a reload is live again without asking.
  await page.reload({ waitUntil: 'load' });
  await waitFor(page, 'the live feed after a reload', () => window.__smagrip?.conn === 'live');

  // ?token= is taken, stored and removed from the address bar.
  await page.evaluate(() => window.localStorage.clear());
  await page.goto(`${base}?token=${encodeURIComponent(token)}`, { waitUntil: 'load' });
  await waitFor(page, 'the live feed from ?token=', () => window.__smagrip?.conn === 'live');
  const where = await page.evaluate(() => ({ search: window.location.search, stored: window.localStorage.getItem('smagrip.token') }));
  if (where.search.includes('token') || where.stored !== token) throw new Error(`?token= handling: ${JSON.stringify(where)}`);
  await page.click('#stop');
  await waitFor(page, 'idle after Stop', () => window.__smagrip.lastSample?.setpoint_c === null);
  await referee('stopped');
}

// The fault banner: unmissable while a fault is latched, the header says so, and
// its Clear button works once the cause is gone.
async function faultScenario(page, base) {
  await page.goto(base, { waitUntil: 'load' });
  await waitFor(page, 'the live feed', () => window.__smagrip?.conn === 'live');
  const before = await page.evaluate(() => ({
    banner: document.getElementById('fault-banner').hidden,
    header: document.getElementById('hdr-state').textContent,
  }));
  if (!before.banner) throw new Error('a fault banner without a fault');
  await referee('healthy', before);
  await waitFor(page, 'the fault banner', () => !document.getElementById('fault-banner').hidden, undefined, 30_000);
  const shown = await page.evaluate(() => {
    const b = document.getElementById('fault-banner');
    const r = b.getBoundingClientRect();
    return {
      text: b.textContent,
      top: r.top,
      width: r.width,
      viewport: window.innerWidth,
      background: getComputedStyle(b).backgroundColor,
      header: document.getElementById('hdr-state').textContent,
      headerBackground: getComputedStyle(document.querySelector('.top')).backgroundColor,
      role: b.getAttribute('role'),
    };
  });
  if (!/sensor|thermistor/.test(shown.text)) throw new Error(`the banner does not name the fault: ${shown.text}`);
  if (shown.top > 150 || shown.width < 0.95 * shown.viewport) throw new Error(`the banner is not across the top: ${JSON.stringify(shown)}`);
  if (shown.header !== 'FAULT') throw new Error(`the header says ${shown.header}`);
  if (shown.role !== 'alert') throw new Error('the banner is not an alert');
  await mkdir(dirname(screenshot), { recursive: true });
  await page.screenshot({ path: screenshot, fullPage: false });
  await referee('fault', shown);
  // The referee repaired the sensor: clear from the banner.
  // A clear is refused (409, the notice says why) until the link has a fresh valid sample.
  const deadline = Date.now() + 30_000;
  while (!(await page.evaluate(() => document.getElementById('fault-banner').hidden))) {
    if (Date.now() > deadline) throw new Error(`the banner stayed: ${await page.textContent('#notice')}`);
    await page.click('#fault-clear');
    await page.evaluate(() => new Promise((r) => setTimeout(r, 1000)));
  }
  await waitFor(page, 'the header to leave FAULT', () => document.getElementById('hdr-state').textContent !== 'FAULT');
  await referee('cleared', { header: await page.textContent('#hdr-state') });
}

// Two springs: a trace and a row each, each row's own setpoint, the all-springs presets.
async function springsScenario(page, base) {
  await page.goto(base, { waitUntil: 'load' });
  await waitFor(page, 'the live feed', () => window.__smagrip?.conn === 'live');
  await waitFor(page, 'both springs live', () => ['left', 'right'].every((n) => window.__smagrip.springSamples[n]));
  const layout = await page.evaluate(() => ({
    panel: !document.getElementById('springs-panel').hidden,
    rows: [...document.querySelectorAll('#springs tr')].map((r) => r.dataset.spring),
    traces: Object.keys(window.__smagrip.columns().springs),
    scope: !document.getElementById('setpoint-scope').hidden,
  }));
  if (!layout.panel || layout.rows.join() !== 'left,right' || layout.traces.join() !== 'left,right' || !layout.scope) {
    throw new Error(`not a two-spring page: ${JSON.stringify(layout)}`);
  }
  const own = async (name, value) => {
    const row = `#springs tr[data-spring="${name}"]`;
    await page.fill(`${row} input`, String(value));
    await page.click(`${row} button[data-action="set"]`);
  };
  await own('left', 40);
  await own('right', 52);
  const reached = (targets) => {
    const s = window.__smagrip.springSamples;
    return Object.entries(targets).every(([n, t]) => s[n]?.setpoint_c === t && Math.abs(s[n].temp_c - t) < 0.6);
  };
  await waitFor(page, 'each spring at its own setpoint', reached, { left: 40, right: 52 });
  // Both traces drawn, each at its own temperature. Waited for, like the samples: a spring
  // held at its setpoint still wanders by a few tenths (CI once read the right trace 0.603 °C
  // off 52 just after its sample was inside the band).
  const drawn = await waitFor(page, 'each trace at its own setpoint', (targets) => {
    const c = window.__smagrip.columns();
    const last = (n) => c.springs[n].temp.filter((v) => v !== null).at(-1);
    const d = { left: last('left'), right: last('right'), rowTemp: document.querySelector('#springs tr[data-spring="right"] .temp').textContent };
    return Object.entries(targets).every(([n, t]) => Math.abs(d[n] - t) < 0.6) && d;
  }, { left: 40, right: 52 });
  await referee('own setpoints', drawn);
  // A preset is the all-springs setpoint.
  await page.click('#presets button[data-preset="45"]');
  await waitFor(page, 'both springs at 45 °C', reached, { left: 45, right: 45 });
  await referee('all springs');
  await page.click('#springs tr[data-spring="right"] button[data-action="stop"]');
  await waitFor(page, 'right idle, left at 45 °C', () => {
    const s = window.__smagrip.springSamples;
    return s.right?.setpoint_c === null && s.left?.setpoint_c === 45;
  });
  await mkdir(dirname(screenshot), { recursive: true });
  await page.screenshot({ path: screenshot, fullPage: true });
  await referee('right stopped');
}

const profile = await mkdtemp(join(tmpdir(), 'smagrip-chromium-'));
let context;
const problems = [];
try {
  context = await chromium.launchPersistentContext(profile, {
    executablePath: CHROMIUM,
    headless: true,
    args: ARGS,
    viewport: { width: 1280, height: 1000 },
    deviceScaleFactor: 1,
  });
  const page = context.pages()[0] ?? (await context.newPage());
  page.on('pageerror', (e) => problems.push(`uncaught: ${e.message}`));
  page.on('console', (m) => {
    if (m.type() !== 'error' && m.type() !== 'warning') return;
    const text = m.text();
    // Refused connections are expected while the daemon restarts.
    if (/ERR_CONNECTION_REFUSED|WebSocket connection to .* failed|ERR_EMPTY_RESPONSE|ERR_CONNECTION_RESET/.test(text)) return;
    if (/Content Security Policy|Refused to/.test(text)) problems.push(`CSP: ${text}`);
    log(`console.${m.type()}: ${text}`);
  });
  const fail = () => {
    if (problems.length) throw new Error(`the page reported: ${problems.join(' | ')}`);
  };

  const started = Date.now();
  if (scenario === 'token') await tokenScenario(page, url);
  else if (scenario === 'fault') await faultScenario(page, url);
  else if (scenario === 'springs') await springsScenario(page, url);
  else await mainScenario(page, fail);
  fail();
  emit('done', { seconds: (Date.now() - started) / 1000 });
} catch (e) {
  log(e instanceof Error ? e.stack ?? e.message : e);
  process.exitCode = 1;
} finally {
  await context?.close().catch(() => {});
  await rm(profile, { recursive: true, force: true }).catch(() => {});
  rl?.close();
  process.stdin.destroy();
}
