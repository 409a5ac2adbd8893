// The telemetry WebSocket, kept open: reconnects with exponential backoff
// (0.5 s doubling to 10 s, with jitter so a restarted daemon is not hit by
// every page at once) and treats a socket that has been silent for STALE_MS
// as dead — the daemon sends a sample every control period, so silence means
// a half-open connection or a stopped loop, which `onclose` alone would not
// tell.

import { type LiveEvent, wsUnauthorized, wsUrl } from './api';

export type ConnState =
  | { kind: 'connecting' }
  | { kind: 'live' }
  | { kind: 'waiting'; retryInMs: number; reason: string }
  | { kind: 'unauthorized'; retryInMs: number };

const MIN_DELAY_MS = 500;
const MAX_DELAY_MS = 10_000;
const STALE_MS = 5_000;

export class Live {
  private ws: WebSocket | null = null;
  private failures = 0;
  private lastMessage = 0;
  private timer: number | undefined;
  /** Successful connections so far (the first is 1). */
  connects = 0;

  constructor(
    private readonly onEvent: (e: LiveEvent) => void,
    private readonly onOpen: () => void,
    private readonly onState: (s: ConnState) => void,
  ) {
    window.setInterval(() => this.watchdog(), 1000);
  }

  /** (Re)connect now, e.g. after the token changed. */
  restart(): void {
    this.drop();
    window.clearTimeout(this.timer);
    this.failures = 0;
    this.open();
  }

  private open(): void {
    this.onState({ kind: 'connecting' });
    let opened = false;
    const ws = new WebSocket(wsUrl());
    this.ws = ws;
    ws.onopen = () => {
      opened = true;
      this.lastMessage = performance.now();
      this.connects += 1;
      this.onState({ kind: 'live' });
      this.onOpen();
    };
    ws.onmessage = (m) => {
      this.lastMessage = performance.now();
      // A connection counts as healthy once data flows, not merely opened.
      this.failures = 0;
      if (typeof m.data !== 'string') return;
      let e: LiveEvent;
      try {
        e = JSON.parse(m.data) as LiveEvent;
      } catch {
        return;
      }
      this.onEvent(e);
    };
    ws.onclose = () => {
      if (this.ws !== ws) return;
      this.ws = null;
      void this.retry(opened ? 'connection lost' : 'daemon unreachable', !opened);
    };
  }

  private async retry(reason: string, probeAuth: boolean): Promise<void> {
    const delay = Math.min(MAX_DELAY_MS, MIN_DELAY_MS * 2 ** this.failures) * (0.8 + 0.4 * Math.random());
    this.failures = Math.min(this.failures + 1, 10);
    window.clearTimeout(this.timer);
    this.timer = window.setTimeout(() => this.open(), delay);
    const unauthorized = probeAuth && (await wsUnauthorized());
    // The retry may already be under way (the probe took its time): it reports itself.
    if (this.ws) return;
    if (unauthorized) this.onState({ kind: 'unauthorized', retryInMs: delay });
    else this.onState({ kind: 'waiting', retryInMs: delay, reason });
  }

  private watchdog(): void {
    const ws = this.ws;
    if (ws && ws.readyState === WebSocket.OPEN && performance.now() - this.lastMessage > STALE_MS) {
      this.drop();
      void this.retry('no data for 5 s', false);
    }
  }

  /** Forget the current socket without triggering its close handler's retry. */
  private drop(): void {
    const ws = this.ws;
    this.ws = null;
    if (ws) {
      ws.onopen = ws.onmessage = ws.onclose = null;
      ws.close();
    }
  }
}
