//! The app's live state, in plain TypeScript: the newest sample, the session and its layers,
//! the events, the rings the plots read, the link's and the loop's health, and the trainer's
//! progress. Network callbacks call `apply`; the frame loop reads. No DOM, no three.js.

import { DEFAULT_SPINE, layerSpans, spineGeometry, type LayerSpan, type SpineGeometry } from "../anatomy";
import type { Anatomy, DeviceView, Event, Health, LiveSample, ServerMessage, SessionView, Time, TissuePath, TrainerEvent, UnknownMessage, VisualAids } from "../net/protocol";
import type { LinkState } from "../net/live";
import { applyTrainer, emptyTrainer, type TrainerView } from "../trainer";
import { Ring } from "./ring";

/** No state frame for this long while connected: the HUD says the data is stale. */
export const STALE_MS = 500;
/** The loop is called unhealthy above this many late ticks in a second (5 %), or any dropped sample. */
export const LATE_TICKS_PER_S = 50;
/** A drop of the saline pressure to this fraction of the track's peak reads as a loss of resistance. */
export const LOR_FRACTION = 0.5;
/** ... provided the peak was at least this (a ligament's pressure, table 14's floor). */
export const LOR_MIN_PEAK_KPA = 14;
/**
 * ... and the pressure itself is under this: the epidural space is 8.5 +- 1.2 kPa (table 14) and
 * the ligaments are drawn no lower than 14.6 kPa (pressures-table14.toml), so a drop from one
 * ligament to a softer one is not called a loss.
 */
export const LOR_MAX_KPA = 12;

export const timeS = (t: Time): number => t.sec + t.nsec * 1e-9;

export interface GaugeReading {
  kpa: number;
  peak: number;
  lor: boolean;
}

/**
 * What the gauge reads for a sample while the plunger is held, kPa: the syringe barrel's pressure
 * (recordings made before the physical syringe: the tissue's pressure as the thesis's gauge read
 * it); null while the plunger is up.
 */
export function gaugeKpa(s: LiveSample): number | null {
  if (!s.syringe_fitted || !s.plunger_pressed) return null;
  return s.syringe ? s.syringe.pressure_kpa : s.pressure_kpa;
}

/** The saline gauge for a sample, given the track's peak pressure so far: null while the plunger is up. */
export function gaugeReading(s: LiveSample | null, peak_kpa: number): GaugeReading | null {
  // Without the syringe on, the plunger presses nothing.
  const kpa = s ? gaugeKpa(s) : null;
  if (!s || kpa === null) return null;
  // The barrel under a thumb reads the thumb's press in every ligament alike, so its fall by half
  // is the loss; the thesis's gauge read each ligament's own pressure, so it also had to fall
  // below the ligaments' floor.
  const below = s.syringe ? true : kpa < LOR_MAX_KPA;
  const lor = peak_kpa >= LOR_MIN_PEAK_KPA && kpa <= peak_kpa * LOR_FRACTION && below && s.in_tissue;
  return { kpa, peak: peak_kpa, lor };
}

/** Something the frame loop shows once: a toast and, maybe, a sound. */
export type News =
  | { kind: "event"; event: Event }
  | { kind: "trainer"; event: TrainerEvent }
  | { kind: "session"; session: SessionView }
  | { kind: "summary" }
  | { kind: "error"; code: string; message: string };

export class Store {
  link: LinkState = { kind: "connecting", attempt: 0 };
  device: DeviceView | null = null;
  rateHz = 0;
  session: SessionView | null = null;
  spans: LayerSpan[] = [];
  sample: LiveSample | null = null;
  health: Health | null = null;
  /** performance.now() of the newest state frame. */
  lastStateAt = Number.NEGATIVE_INFINITY;
  events: Event[] = [];
  /** The layers entered on this track, in order (from entered_layer events). */
  entered: string[] = [];
  trainer: TrainerView = emptyTrainer();
  /** The session's spine and markers from the server (null before a session: the constants). */
  anatomy: Anatomy | null = null;
  spine: SpineGeometry = DEFAULT_SPINE;
  /** The tissues along the latest track's path, as the gateway cast them (null before one). */
  tissuePath: TissuePath | null = null;
  /** Trainer messages came while no session was running (they belong to the one starting). */
  private trainerEarly = false;
  /** The last bad frame or server error, for the status line. */
  lastProblem: string | null = null;
  news: News[] = [];
  /** Depth (mm) and axial force (N) of the current insertion, thinned. */
  readonly forceDepth = new Ring(6000, 2);
  /** Session time (s) and saline pressure (kPa) while the plunger is held; NaN between checks. */
  readonly pressureTime = new Ring(6000, 2);
  /** The deepest the tip went on this track (mm), and the deepest point of the plot. */
  private peakPressure = 0;
  private wasPressed = false;
  private lateWindow: Array<{ at: number; late: number; dropped: number }> = [];
  /** Set whenever something the scene's geometry depends on changed (patient, session). */
  geometryVersion = 0;
  /** Whether the tip has been in tissue on this track (the trail and the plot reset on exit). */
  private inTrack = false;
  /** The session's start on the server's clock (s): the pressure trace's zero. */
  private t0_s: number | null = null;
  /** This session's deepest tip (mm) and its plunger checks, for the summary. */
  deepest_mm = 0;
  pressureChecks = 0;

  constructor(private readonly now: () => number = () => performance.now()) {}

  setLink(s: LinkState): void {
    this.link = s;
  }

  /** Layers to draw before a session (the set-up's preview patient). */
  setPreviewLayers(spans: LayerSpan[]): void {
    if (this.session && this.session.outcome === "running") return;
    this.spans = spans;
    this.geometryVersion++;
  }

  /** The visual aids on in the session (the server's copy of the options), or null before one. */
  get aids(): VisualAids | null {
    return this.session?.options.aids ?? null;
  }

  private setSession(s: SessionView | null, anatomy: Anatomy | null): void {
    const changed = s?.id !== this.session?.id;
    this.session = s;
    if (s) this.spans = layerSpans(s.patient.layers);
    if (s && anatomy !== this.anatomy && (anatomy || changed)) {
      this.anatomy = anatomy;
      this.spine = spineGeometry(anatomy);
      this.geometryVersion++;
    }
    if (changed) {
      this.geometryVersion++;
      this.tissuePath = null;
      this.resetTrack();
      this.pressureTime.clear();
      const keep = this.trainerEarly ? this.trainer : null;
      this.trainer = emptyTrainer();
      if (keep) {
        this.trainer.state = keep.state;
        this.trainer.log = keep.log;
      }
      this.trainerEarly = false;
      this.deepest_mm = 0;
      this.pressureChecks = 0;
      this.t0_s = s ? timeS(s.started) : null;
    }
  }

  private resetTrack(): void {
    this.forceDepth.clear();
    this.entered = [];
    this.peakPressure = 0;
    this.inTrack = false;
  }

  apply(m: ServerMessage): void {
    switch (m.type) {
      case "welcome":
        this.device = m.device;
        this.rateHz = m.rate_hz;
        this.lastStateAt = this.now();
        break;
      case "snapshot": {
        // A page that connects while a session runs (a watcher opened mid-attempt) follows it,
        // as it does one that starts; a fresh snapshot of the same session (a lag) is no news.
        const joined = m.session?.outcome === "running" && m.session.id !== this.session?.id;
        this.setSession(m.session, m.anatomy);
        if (joined && m.session) this.news.push({ kind: "session", session: m.session });
        this.events = m.events.slice(-200);
        this.entered = [];
        for (const e of m.events) if (e.kind === "entered_layer" && e.layer) this.entered.push(e.layer);
        if (m.trainer) this.trainer.state = m.trainer;
        break;
      }
      case "session":
        this.setSession(m.session, m.anatomy);
        if (m.session.outcome === "running") {
          this.events = this.events.filter((e) => timeS(e.time) >= timeS(m.session.started));
        }
        this.news.push({ kind: "session", session: m.session });
        break;
      case "trainer":
        if (!this.running) this.trainerEarly = true;
        this.news.push({ kind: "trainer", event: applyTrainer(this.trainer, m.event, m.state) });
        break;
      case "trainer_state":
        this.trainer.state = m.state;
        break;
      case "summary":
        this.trainer.summary = { session: m.session, summary: m.summary, status: m.status };
        this.news.push({ kind: "summary" });
        break;
      case "state":
        this.applyState(m.sample, m.recent, m.health);
        break;
      case "event":
        this.applyEvent(m.event);
        break;
      case "tissue_path":
        this.tissuePath = m.path;
        break;
      case "error":
        this.lastProblem = `${m.code}: ${m.message}`;
        this.news.push({ kind: "error", code: m.code, message: m.message });
        break;
    }
  }

  /** A message of a type this app does not know (a newer server): said, not acted on. */
  applyUnknown(m: UnknownMessage): void {
    this.lastProblem = `the server sent a message of a type this page does not know: ${m.type}`;
  }

  private applyEvent(e: Event): void {
    if (e.kind === "session_started") {
      // The session itself (its view, its outcome) comes in the `session` message.
      this.events = [];
      this.entered = [];
    }
    this.events.push(e);
    if (this.events.length > 400) this.events.splice(0, this.events.length - 200);
    switch (e.kind) {
      case "session_started":
      case "session_ended":
        break;
      case "entered_layer":
        if (e.layer) this.entered.push(e.layer);
        break;
      case "exit":
        this.inTrack = false;
        break;
      case "contact":
        if (!this.inTrack) this.resetTrack();
        this.inTrack = true;
        break;
      default:
        break;
    }
    this.news.push({ kind: "event", event: e });
  }

  private applyState(s: LiveSample, recent: { t0: Time; dt_ms: number[]; depth_mm: number[]; force_n: number[]; pressure_kpa: number[] }, h: Health): void {
    const now = this.now();
    this.sample = s;
    this.health = h;
    this.lastStateAt = now;
    this.t0_s ??= timeS(s.time);
    const t0 = timeS(recent.t0) - this.t0_s;
    const n = recent.dt_ms.length;
    for (let i = 0; i < n; i++) {
      const d = recent.depth_mm[i]!;
      const f = recent.force_n[i]!;
      if (d > 0 || this.inTrack) {
        const lastD = this.forceDepth.last(0);
        const lastF = this.forceDepth.last(1);
        if (!(Math.abs(d - lastD) < 0.05 && Math.abs(f - lastF) < 0.05)) this.forceDepth.push(d, f);
      }
    }
    // The pressure trace: the plunger's checks, with a gap between them.
    const kpa = gaugeKpa(s);
    if (kpa !== null) {
      for (let i = 0; i < n; i += 4) this.pressureTime.push(t0 + recent.dt_ms[i]! * 1e-3, recent.pressure_kpa[i]!);
      if (s.in_tissue) this.peakPressure = Math.max(this.peakPressure, kpa);
      if (!this.wasPressed && this.running) this.pressureChecks++;
      this.wasPressed = true;
    } else if (this.wasPressed) {
      this.pressureTime.push(timeS(s.time) - this.t0_s, Number.NaN);
      this.wasPressed = false;
    }
    if (s.in_tissue && this.running) this.deepest_mm = Math.max(this.deepest_mm, s.front_mm);
    this.lateWindow.push({ at: now, late: h.late_ticks, dropped: h.dropped_samples });
    while (this.lateWindow.length > 2 && this.lateWindow[0]!.at < now - 1000) this.lateWindow.shift();
  }

  /** Seconds since the last state frame, when it is late enough to say so; null when fresh. */
  staleFor(): number | null {
    if (this.link.kind !== "open") return null;
    const age = this.now() - this.lastStateAt;
    return age > STALE_MS ? age / 1000 : null;
  }

  /** Why the servo loop looks unwell, or null. */
  loopProblem(): string | null {
    const w = this.lateWindow;
    if (w.length < 2) return null;
    const a = w[0]!;
    const b = w[w.length - 1]!;
    const span = Math.max(0.001, (b.at - a.at) / 1000);
    const late = (b.late - a.late) / span;
    if (b.dropped > a.dropped) return `the server dropped ${b.dropped - a.dropped} samples`;
    if (late > LATE_TICKS_PER_S) return `${Math.round(late)} late servo ticks a second`;
    if (this.sample && this.sample.safety_gain < 1 && this.sample.in_tissue) return `the safety layer holds the force at ${Math.round(this.sample.safety_gain * 100)} %`;
    return null;
  }

  /** The saline gauge's reading: null while the plunger is up. */
  gauge(): GaugeReading | null {
    return gaugeReading(this.sample, this.peakPressure);
  }

  /** Whether a session is running. */
  get running(): boolean {
    return this.session?.outcome === "running";
  }

  takeNews(): News[] {
    const n = this.news;
    this.news = [];
    return n;
  }
}
