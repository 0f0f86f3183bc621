//! The HTTP API: small typed fetches with errors that say what the server said.

import type { DeviceView, PatientSpec, PatientView, SessionOptions, SessionView, Time } from "./protocol";

export class ApiError extends Error {
  constructor(
    readonly status: number,
    message: string,
  ) {
    super(message);
  }
}

async function getJson<T>(path: string, signal?: AbortSignal): Promise<T> {
  let r: Response;
  try {
    r = await fetch(path, { signal, headers: { accept: "application/json" } });
  } catch (e) {
    if ((e as Error).name === "AbortError") throw e;
    throw new ApiError(0, `the station does not answer (${(e as Error).message})`);
  }
  const body = (await r.json().catch(() => null)) as unknown;
  if (!r.ok) {
    const msg = body && typeof body === "object" && "error" in body ? String((body as { error: unknown }).error) : r.statusText;
    throw new ApiError(r.status, msg);
  }
  return body as T;
}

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
  session: SessionRow & { outcome: string; patient: PatientView; options: SessionOptions };
  events: unknown[];
}
export const fetchSession = (id: number) => getJson<SessionDetailBody>(`/api/sessions/${id}`);

/** The session view of a stored session that is running now (started at `started`). */
export function sessionViewOf(d: SessionDetailBody, started: Time): SessionView {
  const s = d.session;
  return { id: s.id, trainee: s.trainee, mode: s.mode, options: s.options, patient: s.patient, started, outcome: "running" };
}

export const fetchSessions = (limit = 200) => getJson<SessionRow[]>(`/api/sessions?limit=${limit}`);
