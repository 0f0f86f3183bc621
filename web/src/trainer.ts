//! What the app expects of the server's trainer (issue 6: procedure steps, challenges, score,
//! metrics), read generically so the HUD, the challenge messages and the summary light up when
//! those messages land, whatever their exact final shape. Plain TypeScript: no DOM, no three.js.
//!
//! Shapes accepted (any of the field spellings below; extra fields are ignored):
//!   { type: "trainer" | "progress", score?, step?, next_challenge? | next? }
//!   { type: "challenge", challenge: { id?, name? | title?, points?, status? | done?, detail? } }
//!   { type: "summary", summary?: { score?, challenges?: [...], metrics?: {name: value} } }
//!   an Event whose kind starts with "challenge_" (e.g. challenge_completed, challenge_failed),
//!   its detail naming the challenge;
//!   a snapshot or session carrying a `trainer` object of the first shape.
//! Adapting to the final protocol means editing `readTrainer` only.

export type ChallengeStatus = "done" | "missed" | "failed" | "pending";

export interface Challenge {
  id: string;
  name: string;
  points: number | null;
  status: ChallengeStatus;
  detail: string;
}

export interface Summary {
  score: number | null;
  challenges: Challenge[];
  metrics: Array<{ name: string; value: string }>;
}

export interface TrainerState {
  /** Whether the server has sent anything from a trainer (false: issue 6 not on this server). */
  seen: boolean;
  score: number | null;
  step: string | null;
  next: string | null;
  challenges: Challenge[];
  summary: Summary | null;
}

export const emptyTrainer = (): TrainerState => ({
  seen: false,
  score: null,
  step: null,
  next: null,
  challenges: [],
  summary: null,
});

/** What a trainer message changed, for the HUD's toasts and sounds. */
export type TrainerNews = { kind: "challenge"; challenge: Challenge } | { kind: "summary" } | { kind: "progress" } | null;

type Obj = Record<string, unknown>;
const isObj = (v: unknown): v is Obj => typeof v === "object" && v !== null && !Array.isArray(v);
const str = (v: unknown): string | null => (typeof v === "string" && v.length > 0 ? v : null);
const num = (v: unknown): number | null => (typeof v === "number" && Number.isFinite(v) ? v : null);

const words = (s: string) => s.replace(/_/g, " ").replace(/^./, (c) => c.toUpperCase());

function statusOf(o: Obj): ChallengeStatus {
  const s = str(o.status) ?? str(o.outcome) ?? str(o.state);
  if (s) {
    if (/^(done|completed?|passed|success|ok)$/i.test(s)) return "done";
    if (/^(failed|failure|penalty|penalised)$/i.test(s)) return "failed";
    if (/^(missed|skipped)$/i.test(s)) return "missed";
    return "pending";
  }
  if (o.done === true || o.completed === true) return "done";
  if (o.done === false || o.completed === false) return "missed";
  return "pending";
}

export function readChallenge(v: unknown): Challenge | null {
  if (typeof v === "string") return { id: v, name: words(v), points: null, status: "done", detail: "" };
  if (!isObj(v)) return null;
  const id = str(v.id) ?? str(v.name) ?? str(v.title) ?? str(v.kind);
  if (!id) return null;
  return {
    id,
    name: str(v.title) ?? str(v.label) ?? words(str(v.name) ?? id),
    points: num(v.points) ?? num(v.score),
    status: statusOf(v),
    detail: str(v.detail) ?? str(v.message) ?? "",
  };
}

function readMetrics(v: unknown): Array<{ name: string; value: string }> {
  if (Array.isArray(v)) {
    return v.flatMap((m) =>
      isObj(m) && str(m.name) ? [{ name: words(str(m.name)!), value: String(m.value ?? "") + (str(m.unit) ? ` ${m.unit}` : "") }] : [],
    );
  }
  if (isObj(v)) {
    return Object.entries(v).map(([k, val]) => ({
      name: words(k),
      value: typeof val === "number" ? String(Math.round(val * 100) / 100) : String(val),
    }));
  }
  return [];
}

function upsert(list: Challenge[], c: Challenge): Challenge[] {
  const i = list.findIndex((x) => x.id === c.id);
  if (i < 0) return [...list, c];
  const next = list.slice();
  next[i] = c;
  return next;
}

function readProgress(t: TrainerState, o: Obj): void {
  const score = num(o.score) ?? num(o.points);
  if (score !== null) t.score = score;
  const step = str(o.step) ?? str(o.active_step);
  if (step) t.step = words(step);
  const next = str(o.next_challenge) ?? str(o.next);
  if (next !== null || "next_challenge" in o) t.next = next ? words(next) : null;
  if (Array.isArray(o.challenges)) {
    for (const c of o.challenges) {
      const r = readChallenge(c);
      if (r) t.challenges = upsert(t.challenges, r);
    }
  }
}

/**
 * Reads a message the app's decoder did not know, or an event of an unknown kind, into the
 * trainer state. Returns what changed (null: not a trainer message; nothing changed).
 */
export function readTrainer(t: TrainerState, m: unknown): TrainerNews {
  if (!isObj(m)) return null;
  const type = str(m.type);
  if (type === "trainer" || type === "progress" || type === "score") {
    t.seen = true;
    readProgress(t, isObj(m.trainer) ? m.trainer : m);
    return { kind: "progress" };
  }
  if (type === "challenge") {
    const c = readChallenge(m.challenge ?? m);
    if (!c) return null;
    t.seen = true;
    t.challenges = upsert(t.challenges, c);
    const score = num(m.score);
    if (score !== null) t.score = score;
    return { kind: "challenge", challenge: c };
  }
  if (type === "summary") {
    const s = isObj(m.summary) ? m.summary : m;
    t.seen = true;
    const challenges = Array.isArray(s.challenges) ? s.challenges.map(readChallenge).filter((c): c is Challenge => c !== null) : t.challenges;
    const score = num(s.score) ?? t.score;
    t.summary = { score, challenges, metrics: readMetrics(s.metrics) };
    t.score = score;
    return { kind: "summary" };
  }
  // An event of a kind the protocol does not list yet: challenge_completed and its kin.
  const kind = str(m.kind);
  if (kind && /^challenge/.test(kind)) {
    const status: ChallengeStatus = /fail|penal/.test(kind) ? "failed" : /miss/.test(kind) ? "missed" : "done";
    const id = str(m.challenge) ?? str(m.name) ?? str(m.detail) ?? kind;
    const c: Challenge = { id, name: words(id), points: num(m.points), status, detail: str(m.detail) ?? "" };
    t.seen = true;
    t.challenges = upsert(t.challenges, c);
    return { kind: "challenge", challenge: c };
  }
  return null;
}

/** A snapshot or session view that carries trainer progress (a late client catching up). */
export function readTrainerField(t: TrainerState, holder: unknown): boolean {
  if (!isObj(holder) || !isObj(holder.trainer)) return false;
  t.seen = true;
  readProgress(t, holder.trainer);
  return true;
}
