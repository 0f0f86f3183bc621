//! The HTTP API: small typed fetches with errors that say what the server said. Every request goes
//! through `apiFetch`: it sends the principal's cookie (`same-origin`) and, on a review page, sends
//! a 401 to the sign-in with the page to come back to.

import type { DeviceView, Event, PatientSpec, PatientView, SessionOptions, SessionView, Summary, Time } from "./protocol";

export class ApiError extends Error {
  constructor(
    readonly status: number,
    message: string,
    /** The server's `code` word (`unauthenticated`, `rate_limited`, ...), or "". */
    readonly code = "",
    /** `Retry-After`, s, on a 429. */
    readonly retryAfter_s: number | null = null,
  ) {
    super(message);
  }
}

/** Where a review page that needs a principal sends the user (and back to `next` after). */
export const signInUrl = (next: string): string => `/review/sign-in?next=${encodeURIComponent(next)}`;

/** Whether a 401 on this page goes to the sign-in (review pages other than the sign-in itself). */
function signInOn401(): boolean {
  const p = location.pathname;
  return p.startsWith("/review") && !p.startsWith("/review/sign-in");
}

/** fetch with the principal's cookie; a 401 on a review page goes to the sign-in. */
export async function apiFetch(path: string, init: RequestInit = {}): Promise<Response> {
  const r = await fetch(path, { ...init, credentials: "same-origin" });
  if (r.status === 401 && signInOn401()) location.assign(signInUrl(location.pathname + location.search));
  return r;
}

async function sendJson<T>(method: string, path: string, body: unknown, signal?: AbortSignal): Promise<T> {
  let r: Response;
  try {
    const init: RequestInit = { method, signal, headers: { accept: "application/json" } };
    if (body !== undefined) {
      init.body = JSON.stringify(body);
      init.headers = { accept: "application/json", "content-type": "application/json" };
    }
    r = await apiFetch(path, init);
  } catch (e) {
    if ((e as Error).name === "AbortError") throw e;
    throw new ApiError(0, `the station does not answer (${(e as Error).message})`);
  }
  const text = await r.text().catch(() => "");
  let parsed: unknown = null;
  try {
    parsed = text ? JSON.parse(text) : null;
  } catch {
    parsed = null;
  }
  if (!r.ok) {
    const msg = parsed && typeof parsed === "object" && "error" in parsed ? String((parsed as { error: unknown }).error) : r.statusText;
    const code = parsed && typeof parsed === "object" && "code" in parsed ? String((parsed as { code: unknown }).code) : "";
    throw new ApiError(r.status, msg, code, Number(r.headers.get("retry-after")) || null);
  }
  // A server without the route answers with the web app's page (its fallback): not the API's.
  if (text && parsed === null) throw new ApiError(404, `the server has no ${path.split("?")[0]} yet`, "no_route");
  return parsed as T;
}

const getJson = <T>(path: string, signal?: AbortSignal): Promise<T> => sendJson<T>("GET", path, undefined, signal);

export function patientQuery(p: PatientSpec): string {
  const q = new URLSearchParams({
    weight_kg: String(p.weight_kg),
    height_m: String(p.height_m),
    age_years: String(p.age_years),
  });
  return `/api/patient?${q}`;
}

export const fetchPatient = (p: PatientSpec, signal?: AbortSignal) => getJson<PatientView>(patientQuery(p), signal);

export interface DeviceStatus {
  device: DeviceView;
  ticks: number;
  period_p99_us: number;
  late_ticks: number;
  dropped_samples: number;
  faults: number;
}
export const fetchDevice = () => getJson<DeviceStatus>("/api/device");

export interface SessionRow {
  id: number;
  trainee: string;
  mode: string;
  [key: string]: unknown;
}
/** One stored session, as /api/sessions/{id} gives it (the row carries the patient's view). */
export interface SessionDetailBody {
  session: SessionRow & { outcome: string; patient: PatientView; options: SessionOptions; started_at_s?: number; score?: number | null; attempt_outcome?: string | null };
  events: Event[];
  summary?: Summary | null;
  comments?: Comment[];
  reference?: boolean;
  difficulty?: string;
}
export const fetchSession = (id: number) => getJson<SessionDetailBody>(`/api/sessions/${id}`);

/** The session view of a stored session that is running now (started at `started`). */
export function sessionViewOf(d: SessionDetailBody, started: Time): SessionView {
  const s = d.session;
  return { id: s.id, trainee: s.trainee, mode: s.mode, options: s.options, patient: s.patient, started, outcome: "running" };
}

export const fetchSessions = (limit = 200) => getJson<SessionRow[]>(`/api/sessions?limit=${limit}`);

// ---- Review (docs/review.md) -----------------------------------------------------------------

/** A trainee as the review routes give one. */
export interface Trainee {
  id: number;
  name: string;
  alias: string | null;
  display: string;
  cohort: string;
}

/** Signs the trainee in at the station (creating them); null when the server lacks the route. */
export async function putStationTrainee(t: { name: string; cohort?: string; alias?: string }): Promise<Trainee | null> {
  try {
    return await sendJson<Trainee>("PUT", "/api/station/trainee", t);
  } catch (e) {
    if (e instanceof ApiError && (e.status === 404 || e.status === 405)) return null;
    throw e;
  }
}

/** Every trainee by name, for the set-up's picker (loopback only); null from a server without it. */
export async function fetchStationTrainees(): Promise<Trainee[] | null> {
  try {
    return await getJson<Trainee[]>("/api/station/trainees");
  } catch (e) {
    if (e instanceof ApiError && (e.status === 404 || e.status === 405)) return null;
    throw e;
  }
}

export interface Instructor {
  id: number;
  name: string;
  cohorts: string[];
}
export const signIn = (name: string, password: string) => sendJson<{ token: string; instructor: Instructor; expires_at_s: number }>("POST", "/api/auth/sign-in", { name, password });
export const signOut = () => sendJson<null>("POST", "/api/auth/sign-out", undefined);
export type Me = { kind: "instructor"; instructor: Instructor } | { kind: "trainee"; trainee: Trainee };
export const fetchMe = () => getJson<Me>("/api/auth/me");
export const fetchCohorts = () => getJson<string[]>("/api/cohorts");

export interface BoardRow {
  rank: number;
  trainee_id: number;
  display: string;
  best_score: number;
  attempts: number;
  title: string;
  badges: string[];
  is_me: boolean;
  best_session_id: number;
}
export interface Board {
  mode: string;
  difficulty: string;
  period: string;
  cohort: string;
  week_start_s: number | null;
  entries: number;
  top: BoardRow[];
  window: BoardRow[];
  me: { rank: number; best_score: number; attempts: number; previous_best: number | null; improvement: number | null; personal_best_at_s: number } | null;
}
export const fetchBoard = (q: Record<string, string>) => getJson<Board>(`/api/board?${new URLSearchParams(q)}`);

export interface AttemptRow {
  session_id: number;
  started_at_s: number;
  mode: string;
  difficulty: string;
  score: number | null;
  attempt_outcome: string | null;
  success: boolean;
  metrics: Record<string, number | boolean | null>;
}
export interface TraineePage {
  trainee: Trainee;
  status: { total_score: number; title: string; badges: Array<{ badge: string; attempt: number }> } | null;
  attempts: AttemptRow[];
  cusum: { p0: number; p1: number; alpha: number; beta: number; s: number; h0: number; h1: number; values: number[]; competent_at: number | null; unacceptable_at: number | null };
}
export const fetchTrainee = (id: number, q: Record<string, string>) => getJson<TraineePage>(`/api/trainees/${id}?${new URLSearchParams(q)}`);

export interface SessionListRow extends SessionRow {
  outcome: string;
  started_at_s: number;
  ended_at_s: number | null;
  score: number | null;
  attempt_outcome: string | null;
  trainee_id?: number;
  display?: string;
  difficulty?: string;
  reference?: boolean;
  comments?: number;
}
export const fetchSessionList = (q: Record<string, string>) => getJson<SessionListRow[]>(`/api/sessions?${new URLSearchParams(q)}`);
export interface Comment {
  id: number;
  instructor: string;
  text: string;
  at_s: number;
}
export const addComment = (session: number, text: string) => sendJson<Comment>("POST", `/api/sessions/${session}/comments`, { text });
export const setReference = (session: number, reference: boolean) => sendJson<unknown>("PUT", `/api/sessions/${session}/reference`, { reference });
export const fetchReferences = (mode: string) => getJson<SessionListRow[]>(`/api/references?mode=${encodeURIComponent(mode)}`);
