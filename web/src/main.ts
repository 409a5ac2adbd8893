// The smagrip dashboard (docs/dashboard.md): wires the chart, the live feed
// and the REST calls to the page. Everything shown comes from the daemon:
// the live feed for samples and events, REST for the rest, refreshed on
// (re)connect and on the events that change it. Values from the API reach the
// DOM as text only, never as markup.

import './app.css';
import {
  api,
  ApiError,
  type ControllerKind,
  type ExperimentProgress,
  type Fault,
  getToken,
  type GraspJob,
  type GraspObject,
  type GraspJobSpec,
  type LiveEvent,
  loadToken,
  type RunInfo,
  type Sample,
  setToken,
  type SpringStatus,
  type Status,
} from './api';
import { Chart } from './chart';
import { type ConnState, Live } from './live';

const PRESETS = [35, 40, 45, 50, 55, 60, 65, 70];
const RECENT_RUNS = 10;
const RECENT_JOBS = 15;

function $<T extends HTMLElement = HTMLElement>(id: string): T {
  const el = document.getElementById(id);
  if (!el) throw new Error(`#${id} missing from index.html`);
  return el as T;
}

/** A DOM element with text children (strings are always text, never HTML). */
function h(tag: string, attrs: Record<string, string> = {}, ...children: (Node | string)[]): HTMLElement {
  const el = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) el.setAttribute(k, v);
  for (const c of children) el.append(c);
  return el;
}

const fmt = (v: number | null | undefined, digits: number, unit: string) =>
  typeof v === 'number' && Number.isFinite(v) ? `${v.toFixed(digits)} ${unit}` : '–';

/** "experiment 3/13": the step an identification experiment is playing. */
const experimentLabel = (e: ExperimentProgress) => `experiment ${e.step}/${e.steps}`;

/** A setpoint, `idle`, or `open loop` during an experiment's duty or fan hold. */
const setpointText = (v: { setpoint_c: number | null; experiment?: ExperimentProgress | null }) =>
  v.setpoint_c != null ? fmt(v.setpoint_c, 1, '°C') : v.experiment ? 'open loop' : 'idle';

/** What the page knows, exposed as `window.__smagrip` for the browser test. */
interface DebugView {
  conn: string;
  /** Live samples received over the WebSocket since the page loaded. */
  samples: number;
  /** Samples loaded from GET /api/v1/telemetry at the last (re)connect. */
  historyLoaded: number;
  connects: number;
  lagged: number;
  chartPoints: number;
  lastSample: Sample | null;
  /** Each spring's newest live sample. */
  springSamples: Record<string, Sample>;
  jobs: GraspJob[];
  columns: () => ReturnType<Chart['columns']>;
}

declare global {
  interface Window {
    __smagrip: DebugView;
  }
}

class Dashboard {
  private chart = new Chart($('chart'));
  private live: Live;
  private jobs = new Map<number, GraspJob>();
  private status: Status | null = null;
  private last: Sample | null = null;
  /** The springs' names, in order (from the status). */
  private springs: string[] = [];
  /** Each spring's newest sample. */
  private latest = new Map<string, Sample>();
  /** Live samples that arrived while the history was loading. */
  private buffered: Sample[] | null = null;
  private debug: DebugView;
  private runsTimer: number | undefined;
  private countdown: number | undefined;

  constructor() {
    this.debug = {
      conn: 'connecting',
      samples: 0,
      historyLoaded: 0,
      connects: 0,
      lagged: 0,
      chartPoints: 0,
      lastSample: null,
      springSamples: {},
      jobs: [],
      columns: () => this.chart.columns(),
    };
    window.__smagrip = this.debug;
    this.live = new Live(
      (e) => this.onEvent(e),
      () => void this.resync(),
      (s) => this.showConn(s),
    );
    this.wireControls();
    $<HTMLInputElement>('token').value = loadToken();
    this.live.restart();
    void this.loadObjects();
    // Reads are open: without the live feed (no token yet, or reconnecting) the page
    // still shows the state and keeps the chart going by polling.
    void this.resync();
    window.setInterval(() => {
      void this.refreshStatus();
      if (this.debug.conn !== 'live') void this.pollHistory();
    }, 2000);
  }

  /** Without the live feed: append what the history has that the chart has not. */
  private async pollHistory(): Promise<void> {
    let recent: Sample[];
    try {
      recent = await api<Sample[]>('GET', '/api/v1/telemetry?seconds=900');
    } catch {
      return;
    }
    if (this.debug.conn === 'live' || this.buffered) return;
    const newest = recent[recent.length - 1];
    if (newest && newest.t_s < this.chart.lastT - 1) this.chart.replace(recent);
    else for (const s of recent) this.chart.push(s);
    this.debug.chartPoints = this.chart.length;
    if (newest) this.renderLive(newest);
  }

  // ---- live feed ----

  /** On load and every (re)connect: history, status, jobs and runs afresh (the daemon may have restarted). */
  private async resync(): Promise<void> {
    this.debug.connects = this.live.connects;
    if (this.buffered) return; // a resync is under way; it keeps what arrives meanwhile
    this.buffered = [];
    // The springs first: the chart draws a trace per spring.
    await this.refreshStatus();
    try {
      const history = await api<Sample[]>('GET', '/api/v1/telemetry?seconds=900');
      this.chart.replace(history);
      this.debug.historyLoaded = history.length;
      const newest = history[history.length - 1];
      if (newest && !this.buffered?.length) this.renderLive(newest);
      for (const s of this.buffered ?? []) this.chart.push(s);
    } catch (e) {
      this.notify(e);
    } finally {
      this.buffered = null;
    }
    this.debug.chartPoints = this.chart.length;
    await Promise.all([this.refreshStatus(), this.refreshJobs(), this.refreshRuns()]);
  }

  private onEvent(e: LiveEvent): void {
    switch (e.type) {
      case 'sample':
        this.onSample(e);
        break;
      case 'setpoint_changed':
        this.scheduleRuns();
        break;
      case 'controller_changed':
        // With several springs one spring's switch is not the gripper's: ask the status.
        if (this.springs.length > 1) void this.refreshStatus();
        else this.showController(e.controller);
        break;
      case 'fault':
      case 'faults_cleared':
        void this.refreshStatus();
        break;
      case 'job':
        this.jobs.set(e.job.id, e.job);
        this.renderJobs();
        this.scheduleRuns();
        void this.refreshStatus();
        break;
      case 'store':
        // The daemon's database refuses writes (disk full): recordings are at risk.
        this.notify(e.ok ? null : new Error(`The daemon cannot store recordings: ${e.error ?? 'database error'}`));
        break;
      case 'lagged':
        this.debug.lagged += e.skipped;
        break;
    }
  }

  private onSample(s: Sample): void {
    this.debug.samples += 1;
    this.debug.lastSample = s;
    this.debug.springSamples[s.spring] = s;
    // Engine time going backwards: a new daemon behind the same socket path.
    if (s.t_s < this.chart.lastT - 1) this.chart.replace([]);
    if (this.buffered) this.buffered.push(s);
    else this.chart.push(s);
    this.debug.chartPoints = this.chart.length;
    const before = [...this.latest.values()].reduce((n, x) => n + x.faults.length, 0);
    this.latest.set(s.spring, s);
    const faults = [...this.latest.values()].flatMap((x) => x.faults);
    this.last = s;
    this.renderLive(s);
    if (before !== faults.length) this.renderFaults(faults);
  }

  private showConn(s: ConnState): void {
    const el = $('conn');
    const text = $('conn-text');
    window.clearInterval(this.countdown);
    el.dataset.state = s.kind;
    this.debug.conn = s.kind;
    if (s.kind === 'connecting') text.textContent = 'connecting…';
    else if (s.kind === 'live') text.textContent = 'live';
    else {
      const due = performance.now() + s.retryInMs;
      const label = s.kind === 'unauthorized' ? 'token needed' : s.reason;
      const tick = () => {
        const secs = Math.max(0, Math.ceil((due - performance.now()) / 1000));
        text.textContent = `${label} — retrying in ${secs} s`;
      };
      tick();
      this.countdown = window.setInterval(tick, 500);
      if (s.kind === 'unauthorized') this.notify('The daemon needs an API token for live data and controls: enter it above.');
    }
  }

  // ---- state ----

  private async refreshStatus(): Promise<void> {
    try {
      this.status = await api<Status>('GET', '/api/v1/status');
    } catch {
      return; // the connection indicator tells
    }
    const st = this.status;
    this.setSprings(st.springs);
    this.showState(st.state, st.springs);
    $('st-plant').textContent = `${st.backend} · ${st.plant}${st.backend === 'sim' && st.speed !== 1 ? ` · ${st.speed}×` : ''}`;
    this.showController(st.controller);
    this.renderFaults(st.faults);
    if (!this.last) {
      $('st-temp').textContent = fmt(st.temp_c, 2, '°C');
      $('st-setpoint').textContent = setpointText({ setpoint_c: st.setpoint_c, experiment: st.springs.find((x) => x.experiment)?.experiment });
    }
  }

  /** The springs the daemon has: the chart's traces, the springs table (with several). */
  private setSprings(springs: SpringStatus[]): void {
    const names = springs.map((s) => s.name);
    document.body.dataset.springs = String(names.length);
    $('springs-panel').hidden = names.length < 2;
    $('setpoint-scope').hidden = names.length < 2;
    if (names.join('\n') !== this.springs.join('\n')) {
      this.springs = names;
      this.latest = new Map([...this.latest].filter(([n]) => names.includes(n)));
      this.chart.setSprings(names);
      $('springs').replaceChildren(...springs.map((sp) => this.springRow(sp)));
    }
    for (const sp of springs) {
      if (!this.latest.has(sp.name)) this.renderSpring(sp.name, sp);
      const row = $('springs').querySelector<HTMLElement>(`tr[data-spring="${CSS.escape(sp.name)}"]`);
      row?.querySelector('.controller')?.replaceChildren(sp.controller ?? '–');
    }
  }

  /** A spring's row: its live values and its own setpoint controls. */
  private springRow(sp: SpringStatus): HTMLElement {
    const input = h('input', { type: 'number', min: '30', max: '75', step: '0.5', value: '45', 'aria-label': `${sp.name} setpoint in °C` }) as HTMLInputElement;
    const path = `/api/v1/springs/${encodeURIComponent(sp.name)}/setpoint`;
    const set = this.button('Set', () => {
      const v = input.valueAsNumber;
      if (Number.isFinite(v)) return this.call('PUT', path, { temp_c: v });
      this.notify('Enter a setpoint in °C.');
      return Promise.resolve(false);
    });
    set.dataset.action = 'set';
    const stop = this.button('Stop', () => this.call('DELETE', path));
    stop.classList.add('danger');
    stop.dataset.action = 'stop';
    stop.title = `DELETE ${path}: this spring's heater off`;
    return h(
      'tr',
      { 'data-spring': sp.name },
      h('td', { class: 'spring-name' }, sp.name),
      h('td', {}, h('span', { class: 'badge state' }, '–')),
      h('td', { class: 'temp' }, '–'),
      h('td', { class: 'setpoint' }, '–'),
      h('td', { class: 'actuation wide' }, '–'),
      h('td', { class: 'controller wide' }, sp.controller ?? '–'),
      h('td', {}, h('span', { class: 'own' }, input, set, stop)),
    );
  }

  private renderSpring(name: string, v: { state: string; temp_c: number | null; setpoint_c: number | null; duty_pct: number | null; fan: boolean | null; experiment?: ExperimentProgress | null }): void {
    const row = $('springs').querySelector<HTMLElement>(`tr[data-spring="${CSS.escape(name)}"]`);
    if (!row) return;
    const badge = row.querySelector<HTMLElement>('.state');
    if (badge) {
      const [state, label] = v.state === 'regulating' && v.experiment ? ['experiment', experimentLabel(v.experiment)] : [v.state, v.state];
      badge.textContent = label;
      badge.dataset.state = state;
    }
    row.querySelector('.temp')?.replaceChildren(fmt(v.temp_c, 2, '°C'));
    row.querySelector('.setpoint')?.replaceChildren(setpointText(v));
    row.querySelector('.actuation')?.replaceChildren(v.duty_pct == null ? '–' : `${v.duty_pct.toFixed(0)} % · fan ${v.fan ? 'on' : 'off'}`);
  }

  private renderLive(s: Sample): void {
    const several = this.springs.length > 1;
    if (several) this.renderSpring(s.spring, s);
    const all = several ? this.springs.map((n) => this.latest.get(n)).filter((x): x is Sample => !!x) : [s];
    const each = (f: (x: Sample) => string) => all.map((x) => (several ? `${x.spring} ${f(x)}` : f(x))).join(' · ');
    $('st-temp').textContent = each((x) => fmt(x.temp_c, 2, '°C'));
    $('st-setpoint').textContent = each(setpointText);
    $('st-actuation').textContent = each((x) => `${x.duty_pct.toFixed(0)} % · fan ${x.fan ? 'on' : 'off'}`);
    $('st-time').textContent = fmt(s.t_s, 1, 's');
    const worst = all.some((x) => x.state === 'fault') ? 'fault' : all.some((x) => x.state === 'regulating') ? 'regulating' : 'idle';
    const state = this.status?.state === 'grasping' && worst === 'regulating' ? 'grasping' : worst;
    this.showState(state, all);
  }

  /** The loop's state, in the state panel and in the header (red for a fault); while a spring
   * plays an identification experiment, its step. */
  private showState(state: string, springs: { experiment?: ExperimentProgress | null }[] = []): void {
    const playing = springs.find((x) => x.experiment)?.experiment;
    const [shown, label] = state === 'regulating' && playing ? ['experiment', experimentLabel(playing)] : [state, state];
    for (const id of ['st-state', 'hdr-state']) {
      $(id).textContent = id === 'hdr-state' && shown === 'fault' ? 'FAULT' : label;
      $(id).dataset.state = shown;
    }
    document.body.dataset.fault = String(state === 'fault');
  }

  private showController(kind: ControllerKind | null): void {
    const backend = kind === 'dqn' && this.status?.inference_backend ? ` (${this.status.inference_backend})` : '';
    $('st-controller').textContent = kind ? `${kind}${backend}` : '–';
    for (const b of $('controllers').querySelectorAll<HTMLButtonElement>('button')) {
      b.classList.toggle('active', b.dataset.kind === kind);
      b.setAttribute('aria-pressed', String(b.dataset.kind === kind));
    }
  }

  private renderFaults(faults: Fault[]): void {
    const list = $('faults');
    list.replaceChildren(
      ...(faults.length
        ? faults.map((f) => h('li', {}, h('b', {}, this.springs.length > 1 ? `${f.spring}: ${f.kind}` : f.kind), ` at ${f.t_s.toFixed(1)} s: ${f.detail}`))
        : [h('li', { class: 'none' }, 'none')]),
    );
    $<HTMLButtonElement>('clear-faults').disabled = faults.length === 0;
    // The banner: above everything, as long as any fault is latched.
    const banner = $('fault-banner');
    banner.hidden = faults.length === 0;
    const who = (f: Fault) => (this.springs.length > 1 ? `spring ${f.spring}: ` : '');
    $('fault-summary').textContent = faults.map((f) => `${who(f)}${f.kind} at ${f.t_s.toFixed(1)} s: ${f.detail}`).join(' · ');
    if (faults.length) this.showState('fault');
  }

  // ---- grasp jobs ----

  private async loadObjects(): Promise<void> {
    let objects: GraspObject[];
    try {
      objects = await api<GraspObject[]>('GET', '/api/v1/grasp-objects');
    } catch (e) {
      this.notify(e);
      window.setTimeout(() => void this.loadObjects(), 3000);
      return;
    }
    const select = $<HTMLSelectElement>('job-object');
    select.replaceChildren(
      ...objects.map((o) => {
        const crush = o.crush_force_n == null ? '' : `, crushes at ${o.crush_force_n} N`;
        return h('option', { value: o.name }, `${o.name.replaceAll('_', ' ')} (${o.mass_g} g, μ ${o.friction}${crush})`);
      }),
    );
  }

  private async refreshJobs(): Promise<void> {
    try {
      const jobs = await api<GraspJob[]>('GET', '/api/v1/grasp-jobs');
      this.jobs = new Map(jobs.map((j) => [j.id, j]));
      this.renderJobs();
    } catch (e) {
      this.notify(e);
    }
  }

  private renderJobs(): void {
    const jobs = [...this.jobs.values()].sort((a, b) => b.id - a.id).slice(0, RECENT_JOBS);
    this.debug.jobs = jobs;
    const rows = jobs.map((j) => {
      const attempts = j.attempts.map((a) => `${a.temp_c.toFixed(1)}: ${a.verdict ?? '…'}`).join(', ');
      const actions = h('td', { class: 'actions' });
      if (j.state === 'queued' || j.state === 'running') {
        actions.append(this.button('Cancel', () => this.call('DELETE', `/api/v1/grasp-jobs/${j.id}`)));
      }
      if (j.awaiting_verdict) {
        actions.append(
          this.button('Held', () => this.call('POST', `/api/v1/grasp-jobs/${j.id}/verdict`, { held: true })),
          this.button('Not held', () => this.call('POST', `/api/v1/grasp-jobs/${j.id}/verdict`, { held: false })),
        );
      }
      return h(
        'tr',
        { 'data-job': String(j.id), 'data-state': j.state },
        h('td', {}, String(j.id)),
        h('td', {}, j.object.name.replaceAll('_', ' ')),
        h('td', {}, h('span', { class: 'badge', 'data-state': j.state, title: j.error ?? '' }, j.state)),
        h('td', { class: 'attempts wide' }, attempts || '–'),
        h('td', {}, fmt(j.final_temp_c, 1, '°C')),
        actions,
      );
    });
    $('jobs').replaceChildren(...(rows.length ? rows : [h('tr', {}, h('td', { colspan: '6', class: 'none' }, 'no jobs yet'))]));
  }

  // ---- runs ----

  private scheduleRuns(): void {
    window.clearTimeout(this.runsTimer);
    this.runsTimer = window.setTimeout(() => void this.refreshRuns(), 1000);
  }

  private async refreshRuns(): Promise<void> {
    window.clearTimeout(this.runsTimer);
    let runs: RunInfo[];
    try {
      runs = await api<RunInfo[]>('GET', '/api/v1/runs');
    } catch {
      return;
    } finally {
      // Sample counts grow while a run is active.
      this.runsTimer = window.setTimeout(() => void this.refreshRuns(), 15_000);
    }
    const rows = runs.slice(0, RECENT_RUNS).map((r) =>
      h(
        'tr',
        { 'data-run': String(r.id) },
        h('td', {}, String(r.id)),
        h('td', { class: 'spring-col' }, r.spring),
        h('td', { class: 'wide' }, new Date(r.started_at).toLocaleString()),
        h('td', {}, h('span', { class: 'badge', 'data-state': r.status }, r.status)),
        h('td', { class: 'wide' }, r.controller),
        h('td', {}, fmt(r.first_setpoint_c, 1, '°C')),
        h('td', { class: 'wide' }, String(r.samples)),
        h('td', {}, h('a', { href: `/api/v1/runs/${r.id}/recording.csv`, download: `smagrip-run-${r.id}-${r.spring}.csv` }, 'CSV')),
      ),
    );
    $('runs').replaceChildren(...(rows.length ? rows : [h('tr', {}, h('td', { colspan: '8', class: 'none' }, 'no runs yet'))]));
  }

  // ---- controls ----

  private button(label: string, onClick: () => Promise<unknown>): HTMLButtonElement {
    const b = h('button', { type: 'button' }, label) as HTMLButtonElement;
    b.addEventListener('click', () => void onClick());
    return b;
  }

  /** A mutation; errors go to the notice bar. Returns whether it succeeded. */
  private async call(method: string, path: string, body?: unknown): Promise<boolean> {
    try {
      await api(method, path, body);
      this.notify(null);
      void this.refreshStatus();
      return true;
    } catch (e) {
      this.notify(e);
      return false;
    }
  }

  private setpoint(temp_c: number): Promise<boolean> {
    return this.call('PUT', '/api/v1/setpoint', { temp_c });
  }

  private wireControls(): void {
    $('presets').replaceChildren(
      ...PRESETS.map((c) => {
        const b = this.button(`${c} °C`, () => this.setpoint(c));
        b.dataset.preset = String(c);
        return b;
      }),
    );
    $('setpoint-form').addEventListener('submit', (ev) => {
      ev.preventDefault();
      const v = $<HTMLInputElement>('setpoint').valueAsNumber;
      if (Number.isFinite(v)) void this.setpoint(v);
      else this.notify('Enter a setpoint in °C.');
    });
    $('stop').addEventListener('click', () => void this.call('DELETE', '/api/v1/setpoint'));
    for (const b of $('controllers').querySelectorAll<HTMLButtonElement>('button')) {
      b.addEventListener('click', () => void this.call('PUT', '/api/v1/controller', { kind: b.dataset.kind }));
    }
    $('clear-faults').addEventListener('click', () => void this.call('POST', '/api/v1/faults/clear'));
    $('fault-clear').addEventListener('click', () => void this.call('POST', '/api/v1/faults/clear'));
    $('job-form').addEventListener('submit', (ev) => {
      ev.preventDefault();
      const num = (id: string) => $<HTMLInputElement>(id).valueAsNumber;
      const spec: GraspJobSpec = {
        object: { name: $<HTMLSelectElement>('job-object').value },
        start_c: num('job-start'),
        step_c: num('job-step'),
        hold_s: num('job-hold'),
        max_c: num('job-max'),
      };
      if (!spec.object.name || [spec.start_c, spec.step_c, spec.hold_s, spec.max_c].some((v) => !Number.isFinite(v))) {
        this.notify('Fill in every field of the grasp job.');
        return;
      }
      void (async () => {
        try {
          const job = await api<GraspJob>('POST', '/api/v1/grasp-jobs', spec);
          this.notify(null);
          this.jobs.set(job.id, job);
          this.renderJobs();
        } catch (e) {
          this.notify(e);
        }
      })();
    });
    $('window').addEventListener('change', () => this.chart.setWindow(Number($<HTMLSelectElement>('window').value)));
    $('token-form').addEventListener('submit', (ev) => {
      ev.preventDefault();
      setToken($<HTMLInputElement>('token').value);
      this.notify(getToken() ? 'Token saved in this browser.' : 'Token cleared.');
      this.live.restart();
    });
  }

  /** Show an error or a message in the notice bar; `null` hides it. */
  private notify(e: unknown): void {
    const el = $('notice');
    if (e === null) {
      el.hidden = true;
      return;
    }
    let text: string;
    if (e instanceof ApiError) {
      text = e.status === 401 ? `${e.message} — enter the API token above.` : e.message;
      el.dataset.kind = 'error';
    } else if (e instanceof Error) {
      text = e.message;
      el.dataset.kind = 'error';
    } else {
      text = String(e);
      el.dataset.kind = 'info';
    }
    el.textContent = text;
    el.hidden = false;
  }
}

new Dashboard();
