//! The server's trainer (issue 6: procedure steps, table 15's challenges, score and metrics), as
//! the app keeps and words it: the `trainer` messages' state and events, the `summary` at a
//! session's end, and the pure functions that turn them into the HUD's lines, the toasts and the
//! summary's rows (unit tested). Plain TypeScript: no DOM, no three.js.

import type {
  AttemptOutcome,
  Badge,
  ChallengeResult,
  ChallengeView,
  Metrics,
  Mode,
  ProcedureStep,
  Status,
  Summary,
  Tool,
  TrainerEvent,
  TrainerState,
  VisualAids,
} from "./net/protocol";
import { layerStyle } from "./anatomy";

/** What the app holds of the trainer in the current session. */
export interface TrainerView {
  /** The newest state (null until the server sent one for this session). */
  state: TrainerState | null;
  /** The challenges completed and failed so far, from the events, newest last. */
  log: TrainerEvent[];
  /** The last dural puncture warning's text (the banner stays for the attempt). */
  dural: string | null;
  /** The summary of the session's end. */
  summary: { session: number; summary: Summary; status: Status } | null;
}

export const emptyTrainer = (): TrainerView => ({ state: null, log: [], dural: null, summary: null });

/** Applies a `trainer` message; returns its event for the toasts and sounds. */
export function applyTrainer(t: TrainerView, event: TrainerEvent, state: TrainerState): TrainerEvent {
  t.state = state;
  if (event.type === "challenge_completed" || event.type === "challenge_failed") {
    t.log.push(event);
    if (t.log.length > 200) t.log.splice(0, t.log.length - 200);
  }
  if (event.type === "warning" && event.warning === "dural_puncture") t.dural = event.text;
  return event;
}

// ---- Words ---------------------------------------------------------------------------------

export const MODES: Record<Mode, string> = {
  tutorial: "Tutorial",
  local_anaesthesia: "Local anaesthesia",
  needle_insertion: "Epidural needle insertion",
  full_procedure: "Full procedure",
};

export const STEPS: Record<ProcedureStep, string> = {
  tutorial: "Tutorial: find the landmarks",
  local_anaesthesia: "Local anaesthesia",
  epidural_insertion: "Epidural needle insertion",
  catheter: "Catheter",
};

export const TOOLS: Record<Tool, string> = {
  tuohy: "Tuohy needle",
  anaesthetic_syringe: "Anaesthetic syringe",
  swab: "Swab",
  palpation: "Palpation (fingers)",
  catheter: "Catheter",
};

export const AIDS: Record<keyof VisualAids, string> = {
  depth: "depth readout",
  layers_visible: "tissue layers drawn",
  angles: "angle readout",
  force_readout: "force readout and plot",
};

export const BADGES: Record<Badge, string> = {
  first_success: "First success",
  first_epidural_without_bone: "First epidural without touching bone",
  ten_clean_in_a_row: "Ten clean attempts in a row",
  competent_guided: "Competent, guided (CUSUM)",
  competent_reduced: "Competent, reduced aids (CUSUM)",
  competent_unaided: "Competent, unaided (CUSUM)",
};

const OUTCOMES: Record<AttemptOutcome, string> = {
  success: "Success",
  failed: "Not completed",
  dural_puncture: "Dural puncture",
};

const words = (s: string) => s.replace(/_/g, " ").replace(/^./, (c) => c.toUpperCase());
export const modeLabel = (m: string): string => MODES[m as Mode] ?? words(m);
export const stepLabel = (s: ProcedureStep | null): string => (s === null ? "Every step done" : (STEPS[s] ?? words(s)));
export const toolLabel = (t: Tool): string => TOOLS[t] ?? words(t);
export const badgeLabel = (b: Badge): string => BADGES[b] ?? words(b);
export const outcomeLabel = (o: AttemptOutcome): string => OUTCOMES[o] ?? words(o);

/** 1,900 (the protocol types i64 as bigint; on the wire it is a JSON number). */
export function points(n: number | bigint): string {
  return POINTS.format(Math.round(Number(n)));
}
/** Made once: `toLocaleString` makes a formatter at every call (a third of the HUD's script time). */
const POINTS = new Intl.NumberFormat("en-GB");
const signed = (n: number) => `${n > 0 ? "+" : n < 0 ? "−" : ""}${points(Math.abs(n))}`;

/** The aids that were on, as a sentence's list; "none" when none. */
export function aidsOn(a: VisualAids): string[] {
  return (Object.keys(AIDS) as Array<keyof VisualAids>).filter((k) => a[k]).map((k) => AIDS[k]);
}

// ---- The HUD -------------------------------------------------------------------------------

export interface HudLines {
  score: string;
  step: string;
  next: string;
  /** The next challenge's description, for a tooltip. */
  nextDetail: string;
  tool: string;
  bevel: string;
  catheter: string;
}

export function nextLine(c: ChallengeView | null): string {
  return c ? `${c.name} (${signed(c.points)})` : "—";
}

/** The bevel's angle from cephalad, and where it faces (the catheter goes where it points). */
export function bevelLine(deg: number): string {
  const d = ((((deg + 180) % 360) + 360) % 360) - 180;
  const a = Math.abs(d);
  const where = a <= 20 ? "cephalad" : a >= 160 ? "caudad" : a >= 70 && a <= 110 ? "lateral" : "oblique";
  return `${Math.round(d)}° (${where})`;
}

export function catheterLine(s: TrainerState): string {
  const c = s.catheter;
  if (c.beyond_tip_mm <= 0 && !c.needle_removed && !c.fixed) return "not threaded";
  const parts = [`${c.beyond_tip_mm.toFixed(0)} mm past the tip`, `${c.in_space_mm.toFixed(0)} mm in the space`];
  if (c.needle_removed) parts.push("needle out");
  if (c.fixed) parts.push("fixed");
  if (c.blood) parts.push("BLOOD");
  return parts.join(" · ");
}

/** The HUD's trainer lines: from the server's state, or what the app knows without one. */
export function hudLines(s: TrainerState | null, running: boolean): HudLines {
  if (!s) {
    const none = running ? "waiting for the trainer" : "No attempt running";
    return { score: "—", step: none, next: "—", nextDetail: "", tool: "—", bevel: "—", catheter: "—" };
  }
  return {
    score: points(s.score),
    step: stepLabel(s.step),
    next: nextLine(s.next_challenge),
    nextDetail: s.next_challenge?.description ?? "",
    tool: toolLabel(s.tool),
    bevel: bevelLine(s.bevel_deg),
    catheter: catheterLine(s),
  };
}

// ---- Toasts --------------------------------------------------------------------------------

export type Tone = "ok" | "bad" | "warn" | "info";

/** A trainer event as a calm toast (null: nothing to say, e.g. the warning banner says it). */
export function eventToast(e: TrainerEvent): { text: string; tone: Tone } | null {
  switch (e.type) {
    case "challenge_completed":
      return { text: `✓ ${e.name} ${signed(e.points)}`, tone: "ok" };
    case "challenge_failed":
      return { text: `✗ ${e.name}: ${e.reason}`, tone: "bad" };
    case "step_changed":
      return { text: e.step === null ? "Every step is done: end the attempt (Esc)." : `Next step: ${stepLabel(e.step)}`, tone: "info" };
    case "message":
      return { text: e.text, tone: "info" };
    case "warning":
      return { text: e.text, tone: e.warning === "bone_contact" ? "warn" : "bad" };
  }
}

// ---- The summary ---------------------------------------------------------------------------

const num = (v: number | null, digits: number, unit: string) => (v === null || !Number.isFinite(v) ? "—" : `${(Object.is(Number(v.toFixed(digits)), -0) ? 0 : v).toFixed(digits)}${unit}`);
const secs = (v: number | null) => num(v, 1, " s");

/** The summary's metrics, in a clinician's words and order. */
export function metricRows(m: Metrics): Array<[string, string]> {
  return [
    ["Time to the epidural space", m.time_to_epidural_s === null ? "not reached" : secs(m.time_to_epidural_s)],
    ["Pressure checks", `${m.pressure_checks} (${m.probing === "none" ? "no probing" : `${m.probing} probing`})`],
    ["Overshoot past the space's top", num(m.overshoot_mm, 1, " mm")],
    ["Dural puncture", m.dural_puncture ? "yes" : "no"],
    ["Bone contacts", String(m.bone_contacts)],
    ["Redirections", String(m.redirections)],
    ["Reinsertions", String(m.reinsertions)],
    ["Entry from the midline", num(m.entry_from_midline_mm, 1, " mm")],
    ["Entry from the interspace", num(m.entry_from_interspace_mm, 1, " mm")],
    ["Vertical angle at the skin", m.vertical_deg === null ? "—" : `${num(m.vertical_deg, 1, "°")} (${m.vertical_deviation_deg !== null && Math.abs(m.vertical_deviation_deg) < 0.05 ? "within 10–15°" : `${num(m.vertical_deviation_deg, 1, "°")} outside 10–15°`})`],
    ["Horizontal angle at the skin", m.horizontal_deg === null ? "—" : `${num(m.horizontal_deg, 1, "°")} (${num(m.horizontal_deviation_deg, 1, "°")} from 0°)`],
    ["Peak force", num(m.peak_force_n, 2, " N")],
    ["Duration", secs(m.duration_s)],
  ];
}

/** The most pressure checks the summary lists one by one. */
export const CHECKS_LISTED = 12;

/** One pressure check as the summary's table shows it. */
export interface CheckRow {
  /** Its number in the attempt, from 1. */
  n: number;
  at: string;
  /** The tissue at the tip. */
  where: string;
  /** At a stop, or advancing (the continuous technique) and how far. */
  how: string;
  held: string;
  /** The plunger's force from its peak to its release (a check that met the loss of resistance
   * reads as a force that fell away); empty when nothing pressed it. */
  plunger: string;
}

/**
 * The first [`CHECKS_LISTED`] pressure checks, each a row of its own, and how many more there were.
 * Summaries stored before the checks were kept have none.
 */
export function checkRows(m: Metrics): { rows: CheckRow[]; more: number } {
  const checks = m.checks ?? [];
  const rows = checks.slice(0, CHECKS_LISTED).map((c, i) => ({
    n: i + 1,
    at: secs(c.t_s),
    where: c.layer ? layerStyle(c.layer).label.toLowerCase() : "outside the patient",
    how: Math.abs(c.advanced_mm) < 0.5 ? "at a stop" : `advancing ${num(c.advanced_mm, 1, " mm")}`,
    held: secs(c.held_s),
    plunger: c.peak_force_n > 0 ? `${num(c.peak_force_n, 1, " N")} → ${num(c.end_force_n, 1, " N")}` : "",
  }));
  return { rows, more: Math.max(0, checks.length - CHECKS_LISTED) };
}

export interface ChallengeRow {
  id: string;
  status: "done" | "failed" | "missed" | "not_applicable";
  text: string;
  /** Why it failed; when it happened. */
  detail: string;
}

function row(c: ChallengeResult, status: ChallengeRow["status"]): ChallengeRow {
  const when = c.t_s === null ? "" : `at ${c.t_s.toFixed(1)} s`;
  const pts =
    status === "done" ? signed(c.points) : status === "failed" ? `0 of ${points(c.points)}` : status === "missed" ? `${points(c.points)} missed` : "not applicable";
  return { id: c.id, status, text: `${c.name} (${pts})`, detail: [c.reason ?? "", when].filter(Boolean).join(", ") };
}

/** Completed, then failed, then missed challenges, each with its points; then those the approach
 * cannot complete (a summary from before the approach existed has none). */
export function challengeRows(s: Summary): ChallengeRow[] {
  return [
    ...s.completed.map((c) => row(c, "done")),
    ...s.failed.map((c) => row(c, "failed")),
    ...s.missed.map((c) => row(c, "missed")),
    ...(s.not_applicable ?? []).map((c) => row(c, "not_applicable")),
  ];
}

/** "1,900 points × 1.00 = 1,900". */
export function scoreLine(s: Summary): string {
  const base = `${points(s.points)} points × ${s.multiplier.toFixed(2)} = ${points(s.score)}`;
  return s.outcome === "dural_puncture" ? `${base} (0 after a dural puncture)` : base;
}

/** The record at each level as table rows: level, attempts, CUSUM, and the rates over the last ones. */
export function standingRows(st: Status): string[][] {
  const pct = (x: number | null) => (x === null ? "—" : `${Math.round(x * 100)} %`);
  const per = (x: number | null) => (x === null ? "—" : x.toFixed(2));
  return st.records.map((r) => [
    r.level,
    String(r.attempts),
    r.competent_at === null ? "not yet" : `at attempt ${r.competent_at}`,
    r.recent ? `${pct(r.success_rate)} of ${r.recent}` : "—",
    per(r.dural_punctures_per_attempt),
    per(r.bone_contacts_per_attempt),
  ]);
}

/** The trainee's standing: the title their record earns, what the next one needs, badges. */
export function statusLines(st: Status): { title: string; badges: string[] } {
  const next = st.next_title ? `; for ${st.next_title.title}: ${st.next_title.needs.join("; ")}` : "";
  const streak = st.clean_streak > 0 ? `; ${st.clean_streak} clean in a row` : "";
  return { title: `${st.title}${next}${streak}`, badges: st.badges.map((b) => badgeLabel(b.badge)) };
}
