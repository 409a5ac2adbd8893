// The live chart: temperature and setpoint (°C, left axis), heater duty as
// its 5 s mean (%, right axis: the controller switches every tick, which drawn
// raw is a solid bar at any speed), fan-on periods shaded behind the traces —
// for each spring of the gripper (a colour per spring; shaded: any spring's
// fan on). Each tick brings a sample per spring at the same engine time; they
// share one row of the chart's columns. uPlot draws from
// column arrays; samples are appended as they arrive and the chart is redrawn
// at most once per animation frame, however fast the (accelerated) daemon
// sends them.

import uPlot from 'uplot';
import type { Sample } from './api';

/** Points kept: the longest window (900 s) at the default 0.5 s period, with room. */
const MAX_POINTS = 4000;

const COLORS = {
  temp: '#d1495b',
  setpoint: '#2e4057',
  duty: '#edae49',
  fan: 'rgba(0, 121, 191, 0.14)',
};

/** With several springs: spring i's temperature (its setpoint and duty in the same hue). */
const SPRING_COLORS = ['#d1495b', '#00798c', '#6a4c93', '#8a5a00', '#30638e', '#c03221', '#3d8b37', '#7d5ba6'];

/** One spring's columns, aligned on the chart's time column. */
interface SpringColumns {
  temp: (number | null)[];
  setpoint: (number | null)[];
  duty: (number | null)[];
  /** Mean duty over the last DUTY_MEAN_S engine seconds (what is drawn). */
  dutyMean: (number | null)[];
  fan: number[];
}

const emptyColumns = (): SpringColumns => ({ temp: [], setpoint: [], duty: [], dutyMean: [], fan: [] });

/** Engine seconds of the duty trace's running mean. */
export const DUTY_MEAN_S = 5;

/** Elapsed engine time with its units: `45 s`, `2 min 15 s`, `2 h 02 min`. */
export function elapsed(t: number): string {
  const s = Math.max(0, Math.round(t));
  const h = Math.floor(s / 3600);
  const m = Math.floor((s % 3600) / 60);
  const sec = s % 60;
  if (h) return `${h} h ${String(m).padStart(2, '0')} min${sec ? ` ${sec} s` : ''}`;
  if (m) return `${m} min${sec ? ` ${sec} s` : ''}`;
  return `${sec} s`;
}

export class Chart {
  private t: number[] = [];
  /** Any spring's fan on (the shading). */
  private fanAny: number[] = [];
  private springs: string[] = ['default'];
  private cols = new Map<string, SpringColumns>([['default', emptyColumns()]]);
  private plot: uPlot;
  private pending = false;
  windowS = 300;

  constructor(private readonly el: HTMLElement) {
    this.plot = this.build();
    new ResizeObserver(() => this.plot.setSize(this.size())).observe(el);
  }

  /** The springs to draw, in order (from the status); rebuilds the chart when they change. */
  setSprings(names: string[]): void {
    if (names.length === 0 || names.join('\n') === this.springs.join('\n')) return;
    this.springs = [...names];
    this.cols = new Map(names.map((n) => [n, emptyColumns()]));
    this.t.length = 0;
    this.fanAny.length = 0;
    this.plot.destroy();
    this.plot = this.build();
  }

  private build(): uPlot {
    const fan = this.fanAny;
    const t = this.t;
    const shadeFan = (u: uPlot) => {
      const { left, top, width, height } = u.bbox;
      const ctx = u.ctx;
      ctx.save();
      ctx.fillStyle = COLORS.fan;
      ctx.beginPath();
      ctx.rect(left, top, width, height);
      ctx.clip();
      // Sample i's action holds from t[i] until t[i + 1].
      let start = -1;
      for (let i = 0; i <= t.length; i++) {
        const on = i < t.length && fan[i] === 1;
        if (on && start < 0) start = i;
        if (!on && start >= 0) {
          const end = Math.min(i, t.length - 1);
          const x0 = u.valToPos(t[start], 'x', true);
          const x1 = u.valToPos(t[end], 'x', true);
          ctx.fillRect(x0, top, Math.max(1, x1 - x0), height);
          start = -1;
        }
      }
      ctx.restore();
    };
    const stepped = uPlot.paths.stepped?.({ align: 1 });
    const one = this.springs.length === 1;
    const series: uPlot.Series[] = [{ label: 't', value: (_u, v) => (v == null ? '–' : `${v.toFixed(1)} s`) }];
    this.springs.forEach((name, i) => {
      const color = one ? null : SPRING_COLORS[i % SPRING_COLORS.length];
      const label = (what: string) => (one ? what : `${name} ${what}`);
      series.push(
        {
          label: label('temperature'),
          scale: 'C',
          stroke: color ?? COLORS.temp,
          width: 2,
          points: { show: false },
          value: (_u, v) => (v == null ? '–' : `${v.toFixed(2)} °C`),
        },
        {
          label: label('setpoint'),
          scale: 'C',
          stroke: color ?? COLORS.setpoint,
          width: 1.5,
          dash: [6, 4],
          paths: stepped,
          points: { show: false },
          value: (_u, v) => (v == null ? 'idle' : `${v.toFixed(1)} °C`),
        },
        {
          label: label(`duty (${DUTY_MEAN_S} s mean)`),
          scale: 'pct',
          stroke: color ? `${color}99` : COLORS.duty,
          fill: one ? 'rgba(237, 174, 73, 0.18)' : undefined,
          width: 1.5,
          points: { show: false },
          value: (_u, v) => (v == null ? '–' : `${v.toFixed(0)} %`),
        },
      );
    });
    series.push({
      label: one ? 'fan' : 'fan (any)',
      scale: 'fan',
      stroke: 'rgba(0, 121, 191, 0.5)',
      fill: COLORS.fan,
      paths: () => null,
      points: { show: false },
      value: (_u, v) => (v == null ? '–' : v ? 'on' : 'off'),
    });
    const opts: uPlot.Options = {
      width: this.size().width,
      height: this.size().height,
      cursor: { drag: { x: false, y: false } },
      scales: {
        x: {
          time: false,
          range: (_u, min, max) =>
            this.t.length < 2 ? [0, this.windowS] : [Math.max(min, max - this.windowS), Math.max(max, min + 10)],
        },
        C: {
          range: (_u, min, max) => {
            if (this.t.length === 0 || min == null || max == null) return [20, 60];
            const lo = Math.floor((Math.min(min, 25) - 2) / 5) * 5;
            const hi = Math.ceil((Math.max(max, lo + 10) + 2) / 5) * 5;
            return [lo, hi];
          },
        },
        pct: { range: [0, 100] },
        fan: { range: [0, 1] },
      },
      axes: [
        {
          values: (_u, ticks) => ticks.map(elapsed),
          incrs: [1, 2, 5, 10, 15, 30, 60, 120, 300, 600, 900, 1800, 3600],
          label: 'engine time since start',
          labelSize: 20,
          space: 70,
        },
        { scale: 'C', label: '°C', labelSize: 20, values: (_u, ticks) => ticks.map((v) => v.toFixed(0)) },
        { scale: 'pct', side: 1, label: 'duty %', labelSize: 20, grid: { show: false } },
      ],
      series,
      hooks: { drawClear: [shadeFan] },
    };
    return new uPlot(opts, this.data(), this.el);
  }

  private size(): { width: number; height: number } {
    return { width: Math.max(300, this.el.clientWidth), height: 320 };
  }

  private data(): uPlot.AlignedData {
    const d: (number | null)[][] = [this.t];
    for (const name of this.springs) {
      const c = this.cols.get(name) ?? emptyColumns();
      d.push(c.temp, c.setpoint, c.dutyMean);
    }
    d.push(this.fanAny);
    return d as uPlot.AlignedData;
  }

  /** Number of points held. */
  get length(): number {
    return this.t.length;
  }

  /** Engine time of the newest point, or -Infinity. */
  get lastT(): number {
    return this.t.length ? this.t[this.t.length - 1] : -Infinity;
  }

  /** The first spring's columns (and every spring's in `springs`), for the browser test. */
  columns(): {
    t: number[];
    temp: (number | null)[];
    setpoint: (number | null)[];
    duty: (number | null)[];
    dutyMean: (number | null)[];
    fan: number[];
    springs: Record<string, SpringColumns>;
  } {
    const copy = (c: SpringColumns): SpringColumns => ({
      temp: [...c.temp],
      setpoint: [...c.setpoint],
      duty: [...c.duty],
      dutyMean: [...c.dutyMean],
      fan: [...c.fan],
    });
    const first = copy(this.cols.get(this.springs[0]) ?? emptyColumns());
    return {
      t: [...this.t],
      ...first,
      springs: Object.fromEntries(this.springs.map((n) => [n, copy(this.cols.get(n) ?? emptyColumns())])),
    };
  }

  /** Replace everything (history on load, or a restarted daemon). */
  replace(samples: Sample[]): void {
    this.t.length = 0;
    this.fanAny.length = 0;
    for (const c of this.cols.values()) for (const col of Object.values(c)) col.length = 0;
    for (const s of samples) this.append(s);
    this.redraw();
  }

  push(s: Sample): void {
    this.append(s);
    this.redraw();
  }

  private append(s: Sample): void {
    const cols = this.cols.get(s.spring ?? this.springs[0]);
    if (!cols) return; // a spring this chart does not draw (before the status named them)
    if (s.t_s < this.lastT) return;
    if (s.t_s > this.lastT) {
      // A new tick: a row for every spring, filled as their samples arrive.
      this.t.push(s.t_s);
      this.fanAny.push(0);
      for (const c of this.cols.values()) {
        c.temp.push(null);
        c.setpoint.push(null);
        c.duty.push(null);
        c.dutyMean.push(null);
        c.fan.push(0);
      }
    }
    const i = this.t.length - 1;
    if (cols.duty[i] !== null) return; // this spring's sample of this tick is in already
    cols.temp[i] = typeof s.temp_c === 'number' && Number.isFinite(s.temp_c) ? s.temp_c : null;
    cols.setpoint[i] = s.setpoint_c ?? null;
    cols.duty[i] = s.duty_pct;
    cols.fan[i] = s.fan ? 1 : 0;
    cols.dutyMean[i] = this.meanDuty(cols);
    if (s.fan) this.fanAny[i] = 1;
    const excess = this.t.length - MAX_POINTS;
    if (excess > 0) {
      for (const col of [this.t, this.fanAny]) col.splice(0, excess);
      for (const c of this.cols.values()) for (const col of Object.values(c)) col.splice(0, excess);
    }
  }

  /** Time-weighted mean duty of one spring over the last DUTY_MEAN_S engine seconds (each
   * sample's duty holds until the next sample). */
  private meanDuty(c: SpringColumns): number | null {
    const n = this.t.length;
    const now = this.t[n - 1];
    let sum = 0;
    let span = 0;
    for (let i = n - 1; i > 0 && now - this.t[i] < DUTY_MEAN_S; i--) {
      const d = c.duty[i - 1];
      if (d === null) continue;
      const dt = this.t[i] - this.t[i - 1];
      sum += d * dt;
      span += dt;
    }
    return span > 0 ? sum / span : c.duty[n - 1];
  }

  setWindow(seconds: number): void {
    this.windowS = seconds;
    this.redraw();
  }

  private redraw(): void {
    if (this.pending) return;
    this.pending = true;
    requestAnimationFrame(() => {
      this.pending = false;
      this.plot.setData(this.data());
      // Without a cursor on the chart, the legend shows the newest values.
      const left = this.plot.cursor.left;
      if ((left == null || left < 0) && this.t.length) this.plot.setLegend({ idx: this.t.length - 1 });
    });
  }
}
