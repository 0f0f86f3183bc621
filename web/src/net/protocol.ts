//! The live socket's messages: the generated types from shared-schema (never copied), and a
//! decoder that checks a frame's shape before the app trusts it, with an error a person can read.
//! No DOM, no three.js.

export type * from "../../../shared-schema/ts/protocol";
export { PROTOCOL_VERSION } from "../../../shared-schema/ts/protocol";
import type {
  ClientMessage,
  Event,
  LiveSample,
  ServerMessage,
  SessionView,
} from "../../../shared-schema/ts/protocol";

/** A frame the server sent that this app does not know (a newer server): kept, not dropped. */
export interface UnknownMessage {
  type: string;
  [key: string]: unknown;
}

export type Decoded =
  | { ok: true; known: true; message: ServerMessage }
  | { ok: true; known: false; message: UnknownMessage }
  | { ok: false; error: string };

type Obj = Record<string, unknown>;
const isObj = (v: unknown): v is Obj => typeof v === "object" && v !== null && !Array.isArray(v);
const isNum = (v: unknown): v is number => typeof v === "number" && Number.isFinite(v);
const isVec3 = (v: unknown): v is [number, number, number] =>
  Array.isArray(v) && v.length === 3 && v.every(isNum);
const isTime = (v: unknown) => isObj(v) && isNum(v.sec) && isNum(v.nsec);

function need(cond: boolean, what: string): void {
  if (!cond) throw new Error(what);
}

function checkSample(s: unknown): asserts s is LiveSample {
  need(isObj(s), "sample is not an object");
  const o = s as Obj;
  need(isNum(o.tick) && isTime(o.time), "sample needs tick and time");
  need(isVec3(o.tip_mm) && isVec3(o.direction), "sample needs tip_mm and direction as [x, y, z]");
  need(isNum(o.depth_mm) && isNum(o.front_mm), "sample needs depth_mm and front_mm");
  need(o.layer === null || typeof o.layer === "string", "sample.layer must be a name or null");
  need(isObj(o.force) && isNum((o.force as Obj).axial_n), "sample.force.axial_n is missing");
  need(isVec3(o.model_force_n) && isVec3(o.rendered_force_n), "sample needs model and rendered forces");
  need(isNum(o.vertical_deg) && isNum(o.horizontal_deg), "sample needs its angles");
  need(o.pressure_kpa === null || isNum(o.pressure_kpa), "sample.pressure_kpa must be kPa or null");
  need(typeof o.syringe_fitted === "boolean" && typeof o.plunger_pressed === "boolean", "sample needs syringe_fitted and plunger_pressed");
}

function checkEvent(e: unknown): asserts e is Event {
  need(isObj(e), "event is not an object");
  const o = e as Obj;
  need(typeof o.kind === "string", "event.kind is missing");
  need(isTime(o.time) && isNum(o.depth_mm), "event needs time and depth_mm");
  need(o.layer === null || typeof o.layer === "string", "event.layer must be a name or null");
  need(typeof o.detail === "string", "event.detail is missing");
}

function checkSession(s: unknown): asserts s is SessionView {
  need(isObj(s), "session is not an object");
  const o = s as Obj;
  need(isNum(o.id) && typeof o.trainee === "string" && typeof o.mode === "string", "session needs id, trainee and mode");
  need(isObj(o.patient) && Array.isArray((o.patient as Obj).layers), "session.patient.layers is missing");
  need(typeof o.outcome === "string", "session.outcome is missing");
}

function checkColumns(c: unknown): void {
  need(isObj(c), "recent is not an object");
  const o = c as Obj;
  const cols = ["dt_ms", "depth_mm", "force_n", "pressure_kpa"] as const;
  for (const k of cols) need(Array.isArray(o[k]), `recent.${k} is not a list`);
  const n = (o.dt_ms as unknown[]).length;
  for (const k of cols) need((o[k] as unknown[]).length === n, `recent.${k} has ${(o[k] as unknown[]).length} values, dt_ms has ${n}`);
}

/** Decodes one text frame from /api/live. */
export function decodeServer(text: string): Decoded {
  let v: unknown;
  try {
    v = JSON.parse(text);
  } catch (e) {
    return { ok: false, error: `not JSON: ${(e as Error).message}` };
  }
  if (!isObj(v) || typeof v.type !== "string") return { ok: false, error: "a message must be an object with a type" };
  try {
    switch (v.type) {
      case "welcome":
        need(isNum(v.version) && (v.role === "control" || v.role === "watch"), "welcome needs version and role");
        need(isNum(v.rate_hz) && isObj(v.device), "welcome needs rate_hz and device");
        break;
      case "snapshot":
        need(v.session === null || isObj(v.session), "snapshot.session must be a session or null");
        if (v.session !== null) checkSession(v.session);
        need(Array.isArray(v.events), "snapshot.events is not a list");
        (v.events as unknown[]).forEach(checkEvent);
        break;
      case "state":
        checkSample(v.sample);
        checkColumns(v.recent);
        need(isObj(v.health) && isNum((v.health as Obj).ticks), "state.health is missing");
        break;
      case "event":
        checkEvent(v.event);
        break;
      case "error":
        need(typeof v.code === "string" && typeof v.message === "string", "error needs code and message");
        break;
      default:
        return { ok: true, known: false, message: v as UnknownMessage };
    }
  } catch (e) {
    return { ok: false, error: `${v.type}: ${(e as Error).message}` };
  }
  return { ok: true, known: true, message: v as unknown as ServerMessage };
}

/** Encodes a client message (the types make a wrong one a compile error). */
export function encodeClient(m: ClientMessage): string {
  return JSON.stringify(m);
}

/** Why the server closed the socket, by its close codes (protocol::close). */
export const CLOSE_REASONS: Record<number, string> = {
  4000: "this page speaks a protocol version the server does not",
  4001: "the server expected a hello",
  4002: "another client controls the station",
  4003: "control is accepted only from the station itself",
  4004: "too many messages",
  4005: "the server is shutting down",
};
