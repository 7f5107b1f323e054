// The service's HTTP contract (../../docs/API.md), as the dashboard uses it.

import { authHeaders, reportAuthProblem } from './auth';

export type Status = 'queued' | 'running' | 'succeeded' | 'failed' | 'cancelled';

export interface Job {
  id: string;
  name?: string | null;
  status: Status;
  progress: number;
  created_at: string | null;
  started_at: string | null;
  finished_at: string | null;
  error: string | null;
  spec?: Spec;
}

export interface Spec {
  name?: string;
  preset?: string;
  time?: { mesh_periods?: number; steps_per_period?: number };
  /** Preset overrides; `mesh_contact` is `backlash` for the backlash mesh (absent for the linear one). */
  model?: { mesh_contact?: string; backlash?: number; [k: string]: unknown };
  uncertain?: { parameter: string; distribution: Record<string, unknown> }[];
  solvers?: { method: string; label?: string; order?: number; samples?: number; nodes?: number; seed?: number }[];
  outputs?: string[];
  quantities?: { output: string; statistic?: string; label?: string; thresholds?: number[] }[];
  [k: string]: unknown;
}

export interface Series {
  mean: number[];
  std: number[];
  mean_stderr?: number[];
  std_stderr?: number[];
}

export interface SolverResult {
  label: string;
  method: string;
  elapsed_s: number;
  series: Record<string, Series>;
  samples?: number;
  error_estimate?: number;
  runs?: number;
  system_size?: number;
  warnings?: string[];
  elements?: Element[];
  adaptive?: AdaptiveInfo;
  stability?: StabilityMap;
  stability_others?: StabilityMap[];
  sensitivity?: Sensitivity;
  quantities?: Record<string, Quantity>;
}

/** The distribution of one quantity of interest over the uncertain inputs. */
export interface Quantity {
  mean: number;
  std: number;
  /** By the probability's shortest decimal form (`"0.05"`). */
  quantiles: Record<string, number>;
  quantiles_ci95?: Record<string, [number, number]>;
  histogram: { edges: number[]; density: number[] };
  exceedance: { threshold: number; probability: number; ci95?: [number, number] }[];
  from: 'samples' | 'surrogate' | string;
  draws: number;
}

/** Sobol indices, one per parameter in `parameters`' order. */
export interface Indices {
  first_order: number[];
  total: number[];
  first_order_ci95?: [number, number][];
  total_ci95?: [number, number][];
}

export interface Sensitivity {
  parameters: string[];
  outputs: Record<string, Indices>;
  quantities?: Record<string, Indices>;
}

/** A Floquet stability map of one parameter. */
export interface StabilityMap {
  parameter: string;
  values: number[];
  max_multiplier: number[];
  unstable_intervals: [number, number][];
  probability_unstable: number;
  range: [number, number];
  checks: { value: number; multiplier: number; newmark_multiplier: number; integrated: number }[];
}

/** One element of the adaptive solver's partition. */
export interface Element {
  bounds: [number, number][];
  germ_bounds: [number, number][];
  probability: number;
  indicator: number;
  excluded: boolean;
}

export interface AdaptiveInfo {
  converged: boolean;
  elements: number;
  truncation: number;
  tail_probability: number;
  excluded_probability: number;
}

export interface JobResult {
  job_id: string;
  t: number[];
  solvers: SolverResult[];
}

export interface FieldError {
  path: string;
  message: string;
}

export interface Problem {
  type?: string;
  title?: string;
  status?: number;
  detail?: string;
  errors?: FieldError[];
}

export class HttpError extends Error {
  constructor(
    readonly status: number,
    readonly problem: Problem,
  ) {
    super(problem.detail || problem.title || `HTTP ${status}`);
  }
}

async function parse(res: Response): Promise<unknown> {
  const text = await res.text();
  if (!text) return null;
  try {
    return JSON.parse(text);
  } catch {
    return { detail: text.slice(0, 300) };
  }
}

export async function request<T>(method: string, url: string, body?: string): Promise<T> {
  const res = await fetch(url, {
    method,
    headers: {
      ...(body === undefined ? { Accept: 'application/json' } : { 'Content-Type': 'application/json', Accept: 'application/json' }),
      ...authHeaders(),
    },
    body,
  });
  const doc = await parse(res);
  if (!res.ok) {
    const problem = (doc && typeof doc === 'object' ? doc : {}) as Problem;
    reportAuthProblem(res.status, problem.detail ?? res.statusText);
    throw new HttpError(res.status, { status: res.status, title: res.statusText, ...problem });
  }
  return doc as T;
}

/** `GET /v1/jobs` answers a page; accept a bare array or the first array inside an object. */
export function jobsOf(page: unknown): { jobs: Job[]; next: string | null } {
  if (Array.isArray(page)) return { jobs: page as Job[], next: null };
  if (page && typeof page === 'object') {
    const o = page as Record<string, unknown>;
    const list = (['jobs', 'items', 'data', 'results'].map((k) => o[k]).find(Array.isArray) ??
      Object.values(o).find(Array.isArray) ??
      []) as Job[];
    const cursor = ['next_cursor', 'next', 'cursor', 'next_page_token'].map((k) => o[k]).find((v) => typeof v === 'string' || typeof v === 'number');
    return { jobs: list, next: cursor === undefined ? null : String(cursor) };
  }
  return { jobs: [], next: null };
}

export const api = {
  jobs: (cursor?: string | null) =>
    request<unknown>('GET', cursor ? `/v1/jobs?limit=30&cursor=${encodeURIComponent(cursor)}` : '/v1/jobs?limit=30').then(jobsOf),
  job: (id: string) => request<Job>('GET', `/v1/jobs/${encodeURIComponent(id)}`),
  submit: (body: string) => request<Job>('POST', '/v1/jobs', body),
  cancel: (id: string) => request<unknown>('POST', `/v1/jobs/${encodeURIComponent(id)}/cancel`),
  /** A view of the result; no `outputs` keeps every series. */
  result: (id: string, outputs: string[], maxPoints?: number) => {
    const q = new URLSearchParams();
    if (outputs.length) q.set('outputs', outputs.join(','));
    if (maxPoints) q.set('max_points', String(maxPoints));
    return request<JobResult>('GET', `/v1/jobs/${encodeURIComponent(id)}/result?${q}`);
  },
  preset: (name: string) => request<Record<string, unknown>>('GET', `/v1/presets/${encodeURIComponent(name)}`),
  examples: () => request<{ examples: { name: string; text: string }[] }>('GET', '/assets/examples.json'),
  health: () => fetch('/healthz').then((r) => r.ok),
};

export const resultUrl = (id: string) => `/v1/jobs/${encodeURIComponent(id)}/result`;
export const csvUrl = (id: string) => `/v1/jobs/${encodeURIComponent(id)}/result.csv`;
export const eventsUrl = (id: string) => `/v1/jobs/${encodeURIComponent(id)}/events`;
