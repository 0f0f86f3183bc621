//! The HTTP API: small typed fetches with errors that say what the server said. Every request goes
//! through `apiFetch`: it sends the principal's cookie (`same-origin`) and, on a review page, sends
//! a 401 to the sign-in with the page to come back to. The bodies' types are generated from the
//! gateway's (shared-schema/ts/api.ts, never copied); `/api/device`'s is still written here.

export type * from "../../../shared-schema/ts/api";
import type {
  Agreement,
  BoardBody,
  CohortChange,
  Comment,
  ErrorBody,
  Me,
  NewCohort,
  NewComment,
  Placement,
  NewRating,
  Rating,
  ReferenceMark,
  SessionDetail,
  SessionListed,
  SessionRatings,
  SignIn,
  SignedIn,
  StationTrainee,
  Trainee,
  TraineePage,
} from "../../../shared-schema/ts/api";
import type { DeviceView, PatientSpec, PatientView } from "./protocol";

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
    const body = parsed && typeof parsed === "object" ? (parsed as Partial<ErrorBody>) : {};
    const msg = body.error !== undefined ? String(body.error) : r.statusText;
    const code = body.code !== undefined ? String(body.code) : "";
    throw new ApiError(r.status, msg, code, Number(r.headers.get("retry-after")) || null);
  }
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

/** One stored session, as /api/sessions/{id} gives it (the row carries the patient's view). */
export const fetchSession = (id: number) => getJson<SessionDetail>(`/api/sessions/${id}`);

// ---- Review (docs/review.md) -----------------------------------------------------------------

/** Signs the trainee in at the station (creating them). */
export const putStationTrainee = (t: StationTrainee) => sendJson<Trainee>("PUT", "/api/station/trainee", t);

/** Every trainee by name, for the set-up's picker (loopback only). */
export const fetchStationTrainees = () => getJson<Trainee[]>("/api/station/trainees");

export const signIn = (name: string, password: string) => sendJson<SignedIn>("POST", "/api/auth/sign-in", { name, password } satisfies SignIn);
export const signOut = () => sendJson<null>("POST", "/api/auth/sign-out", undefined);
export const fetchMe = () => getJson<Me>("/api/auth/me");
export const fetchCohorts = () => getJson<string[]>("/api/cohorts");
/** Adds a cohort to the roster; the instructor's cohorts after it. */
export const createCohort = (name: string) => sendJson<string[]>("POST", "/api/cohorts", { name } satisfies NewCohort);
/** Places a trainee in a cohort: the change logged, or null when they were in it already (204). */
export const placeTrainee = (id: number, cohort: string) => sendJson<CohortChange | null>("PUT", `/api/trainees/${id}/cohort`, { cohort } satisfies Placement);

export const fetchBoard = (q: Record<string, string>) => getJson<BoardBody>(`/api/board?${new URLSearchParams(q)}`);

export const fetchTrainee = (id: number, q: Record<string, string>) => getJson<TraineePage>(`/api/trainees/${id}?${new URLSearchParams(q)}`);

/** A station's running attempt as the hub lists it (`tuohy_protocol::hub::LiveStation`). */
export interface LiveStation {
  id: number;
  site: string;
  station: string;
  attempt: { uuid: string; trainee: string; cohort: string; mode: string; started_at_s: number };
}
/** The hub's stations with an attempt running within the instructor's grants. */
export const fetchLiveStations = () => getJson<LiveStation[]>("/api/hub/v1/live/stations");

export const fetchSessionList = (q: Record<string, string>) => getJson<SessionListed[]>(`/api/sessions?${new URLSearchParams(q)}`);
export const addComment = (session: number, text: string) => sendJson<Comment>("POST", `/api/sessions/${session}/comments`, { text } satisfies NewComment);
export const setReference = (session: number, reference: boolean) => sendJson<ReferenceMark>("PUT", `/api/sessions/${session}/reference`, { reference } satisfies ReferenceMark);
export const fetchReferences = (mode: string) => getJson<SessionListed[]>(`/api/references?mode=${encodeURIComponent(mode)}`);
export const fetchRatings = (session: number) => getJson<SessionRatings>(`/api/sessions/${session}/ratings`);
export const putRating = (session: number, body: NewRating) => sendJson<Rating>("PUT", `/api/sessions/${session}/rating`, body);
export const fetchAgreement = (cohort: string) => getJson<Agreement>(`/api/cohorts/${encodeURIComponent(cohort)}/agreement`);
