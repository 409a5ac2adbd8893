// The daemon's REST API (docs/api.md) as the page uses it, and the token.
//
// Reads are open; mutations and the WebSocket need the bearer token when the
// daemon has one. The token comes from the page's field or `?token=` (which is
// then removed from the address bar) and is kept in localStorage.

export type ControllerKind = 'dqn' | 'pid' | 'bangbang' | 'mpc';

export interface Fault {
  kind: string;
  t_s: number;
  detail: string;
  /** The spring whose supervisor latched it. */
  spring: string;
}

/** Where an identification experiment is (`PUT /api/v1/springs/{name}/experiment`). */
export interface ExperimentProgress {
  step: number;
  steps: number;
  elapsed_s: number;
  duration_s: number;
}

export interface Sample {
  type?: 'sample';
  t_s: number;
  temp_c: number | null;
  setpoint_c: number | null;
  action: number;
  duty_pct: number;
  fan: boolean;
  controller: ControllerKind;
  state: 'idle' | 'regulating' | 'fault';
  faults: Fault[];
  /** The spring this sample is of (`default` with one spring). */
  spring: string;
  /** The experiment it plays, if any. */
  experiment?: ExperimentProgress | null;
}

/** One spring now (`GET /api/v1/springs`). */
export interface SpringStatus {
  name: string;
  state: 'idle' | 'regulating' | 'fault';
  temp_c: number | null;
  setpoint_c: number | null;
  duty_pct: number | null;
  fan: boolean | null;
  controller: ControllerKind | null;
  inference_backend: string | null;
  plant: string;
  channel: number;
  faults: Fault[];
  experiment?: ExperimentProgress | null;
}

export interface Status {
  state: string;
  temp_c: number | null;
  setpoint_c: number | null;
  duty_pct: number | null;
  fan: boolean | null;
  controller: ControllerKind | null;
  inference_backend: string | null;
  backend: string;
  plant: string;
  faults: Fault[];
  uptime_s: number;
  engine_time_s: number | null;
  speed: number;
  grasp_job: number | null;
  springs: SpringStatus[];
}

export interface GraspObject {
  name: string;
  mass_g: number;
  friction: number;
  crush_force_n: number | null;
}

export interface Attempt {
  temp_c: number;
  verdict: 'held' | 'slipped' | 'crushed' | null;
  mean_temp_c: number | null;
  note: string | null;
}

export type JobState = 'queued' | 'running' | 'succeeded' | 'failed' | 'cancelled' | 'interrupted';

export interface GraspJob {
  id: number;
  state: JobState;
  object: GraspObject;
  attempts: Attempt[];
  final_temp_c: number | null;
  awaiting_verdict?: boolean;
  error: string | null;
  created_at: string;
  finished_at: string | null;
}

export interface GraspJobSpec {
  object: { name: string };
  start_c: number;
  step_c: number;
  hold_s: number;
  max_c: number;
}

export interface RunInfo {
  id: number;
  started_at: string;
  ended_at: string | null;
  status: string;
  controller: string;
  backend: string;
  plant: string;
  spring: string;
  first_setpoint_c: number;
  samples: number;
}

/** Every message on /api/v1/telemetry/ws. */
export type LiveEvent =
  | (Sample & { type: 'sample' })
  | { type: 'setpoint_changed'; t_s: number; spring: string; setpoint_c: number | null }
  | { type: 'controller_changed'; t_s: number; spring: string; controller: ControllerKind }
  | { type: 'fault'; fault: Fault }
  | { type: 'faults_cleared'; t_s: number; cleared: number }
  | { type: 'job'; job: GraspJob }
  | { type: 'store'; ok: boolean; error: string | null; since: string | null }
  | { type: 'lagged'; skipped: number };

const TOKEN_KEY = 'smagrip.token';

export class ApiError extends Error {
  constructor(
    readonly status: number,
    readonly code: string,
    message: string,
  ) {
    super(message);
  }
}

let token = '';

/** Reads the token from `?token=` (and forgets it in the address bar) or localStorage. */
export function loadToken(): string {
  const url = new URL(window.location.href);
  const fromUrl = url.searchParams.get('token');
  if (fromUrl !== null) {
    setToken(fromUrl);
    url.searchParams.delete('token');
    window.history.replaceState(null, '', url.toString());
  } else {
    try {
      token = window.localStorage.getItem(TOKEN_KEY) ?? '';
    } catch {
      token = '';
    }
  }
  return token;
}

export function setToken(t: string): void {
  token = t.trim();
  try {
    if (token) window.localStorage.setItem(TOKEN_KEY, token);
    else window.localStorage.removeItem(TOKEN_KEY);
  } catch {
    // Storage can be disabled; the token then lasts as long as the page.
  }
}

export function getToken(): string {
  return token;
}

/** The WebSocket URL on this origin, with the token as a query parameter. */
export function wsUrl(): string {
  const u = new URL('/api/v1/telemetry/ws', window.location.href);
  u.protocol = u.protocol === 'https:' ? 'wss:' : 'ws:';
  if (token) u.searchParams.set('token', token);
  return u.toString();
}

/**
 * Whether the daemon refuses the WebSocket for lack of a (right) token. A
 * browser cannot see why an upgrade failed, so this asks the same URL over
 * plain HTTP: the auth layer answers 401 before the upgrade handler does.
 */
export async function wsUnauthorized(): Promise<boolean> {
  const u = new URL('/api/v1/telemetry/ws', window.location.href);
  if (token) u.searchParams.set('token', token);
  try {
    const r = await fetch(u, { cache: 'no-store' });
    return r.status === 401;
  } catch {
    return false;
  }
}

export async function api<T>(method: string, path: string, body?: unknown): Promise<T> {
  const headers: Record<string, string> = { accept: 'application/json' };
  // Every change is JSON, even without a body: the daemon refuses anything else
  // (a cross-site form cannot send it), docs/api.md, Security.
  if (method !== 'GET') headers['content-type'] = 'application/json';
  if (token && method !== 'GET') headers.authorization = `Bearer ${token}`;
  let r: Response;
  try {
    r = await fetch(path, {
      method,
      headers,
      body: body === undefined ? undefined : JSON.stringify(body),
      cache: 'no-store',
    });
  } catch {
    throw new ApiError(0, 'network', `${method} ${path}: the daemon is unreachable`);
  }
  const text = await r.text();
  let json: unknown = null;
  try {
    json = text ? JSON.parse(text) : null;
  } catch {
    json = null;
  }
  if (!r.ok) {
    const err = (json as { error?: { code?: string; message?: string } } | null)?.error;
    throw new ApiError(r.status, err?.code ?? String(r.status), err?.message ?? `${method} ${path}: HTTP ${r.status}`);
  }
  return json as T;
}
