//! The simulated stylus, for a station without a Touch: the keyboard, the mouse (over the
//! cross-section) and a gamepad move a hand pose (entry point on the skin, angles, depth along
//! the axis) and press buttons 1 and 2. Each frame it yields the hand_target to send, if the
//! pose changed. The button equivalents go as set_syringe / set_plunger (the servo loop's
//! "keyboard equivalents" of buttons 1 and 2), so they work with a real Touch too. No three.js.

import { directionOf } from "../anatomy";
import type { ClientMessage, LiveSample, SyringeContents } from "../net/protocol";

/** Speeds: mm/s along the axis, degrees/s of tilt, mm/s of the entry point. */
export const ADVANCE_MM_S = 4;
export const FAST_ADVANCE_MM_S = 12;
export const TILT_DEG_S = 10;
export const SLIDE_MM_S = 10;
/** The hand's target never gets further than this ahead of the tip (a hand does not push 50 N). */
export const MAX_LEAD_MM = 4;
/** Where the hand starts: above the L3-L4 interspace, aimed 12 degrees towards the head. */
export const START = { x: 0, y: 0, vertical: 12, horizontal: 0, depth: -15 };

export interface Pose {
  x: number;
  y: number;
  vertical: number;
  horizontal: number;
  depth: number;
}

type Held = Record<string, boolean>;

export class Stylus {
  pose: Pose = { ...START };
  private held: Held = {};
  private sent = "";
  private sentAt = 0;
  private wheel = 0;
  private dragTilt = 0;
  private padA = false;
  private padPlunger = false;
  /** How hard the pad presses the plunger, 0..1, in tenths. */
  private padPress = 0;
  private plungerKeys = false;
  /** Commands to send this frame besides the hand target (syringe, plunger). */
  private out: ClientMessage[] = [];
  /** The newest sample, for toggling the syringe and limiting the lead. */
  sample: LiveSample | null = null;
  enabled = true;

  /** Keys the stylus uses (the page does not scroll or type with them while it has focus). */
  static readonly KEYS = new Set(["w", "s", "i", "k", "j", "l", "arrowleft", "arrowright", "arrowup", "arrowdown", "1", "2", "9", " "]);

  keyDown(key: string, shift: boolean, repeat: boolean): boolean {
    const k = key.toLowerCase();
    if (!Stylus.KEYS.has(k)) return false;
    this.held[k] = true;
    this.held.shift = shift;
    if (k === "1" && !repeat) this.toggleSyringe("saline");
    if (k === "9" && !repeat) this.toggleSyringe("air");
    if ((k === "2" || k === " ") && !this.plungerKeys) {
      this.plungerKeys = true;
      this.out.push({ type: "set_plunger", pressed: true });
    }
    return true;
  }

  keyUp(key: string, shift: boolean): boolean {
    const k = key.toLowerCase();
    this.held.shift = shift;
    if (!Stylus.KEYS.has(k)) return k === "shift";
    this.held[k] = false;
    // Letting go of W holds the needle still: the hand stops pushing rather than catching up.
    if (k === "w" && this.sample?.in_tissue) this.pose.depth = Math.min(this.pose.depth, this.sample.depth_mm + 0.5);
    if ((k === "2" || k === " ") && this.plungerKeys && !this.held["2"] && !this.held[" "]) {
      this.plungerKeys = false;
      this.out.push(this.padPlungerMessage());
    }
    return true;
  }

  /** The page lost focus: nothing stays held (the needle must not keep advancing). */
  releaseAll(): void {
    const wasPressed = this.plungerKeys || this.padPlunger;
    this.held = {};
    this.plungerKeys = false;
    this.padPlunger = false;
    if (wasPressed) this.out.push({ type: "set_plunger", pressed: false });
  }

  /** Mouse wheel over the cross-section: positive advances (mm). */
  wheelBy(mm: number): void {
    this.wheel += mm;
  }

  /** Mouse drag on the cross-section: degrees of vertical tilt. */
  tiltBy(deg: number): void {
    this.dragTilt += deg;
  }

  /** The plunger as the pad holds it: pressed as hard as its trigger (a full press says no press), or up. */
  private padPlungerMessage(): ClientMessage {
    return this.padPlunger && this.padPress < 1 ? { type: "set_plunger", pressed: true, press: this.padPress } : { type: "set_plunger", pressed: this.padPlunger };
  }

  /** Takes the syringe off, or fits a full one holding `contents`. */
  private toggleSyringe(contents: SyringeContents): void {
    const fitted = this.sample?.syringe_fitted ?? false;
    this.out.push(fitted ? { type: "set_syringe", fitted: false } : { type: "set_syringe", fitted: true, contents });
  }

  reset(): void {
    this.pose = { ...START };
    this.sent = "";
  }

  /**
   * Gamepads connected, by the browser's events: a page sees a pad only after its
   * `gamepadconnected`, and polling `getGamepads()` 100 times a second without one was a visible
   * part of the page's script time.
   */
  private pads = 0;
  private listening = false;
  /** Removes the gamepad listeners (`dispose`). */
  private readonly listeners = new AbortController();

  private listenForPads(): void {
    this.listening = true;
    if (typeof window === "undefined") return;
    const { signal } = this.listeners;
    window.addEventListener("gamepadconnected", () => this.pads++, { signal });
    window.addEventListener("gamepaddisconnected", () => (this.pads = Math.max(0, this.pads - 1)), { signal });
  }

  /** Removes the gamepad listeners; a tick after this listens no more. */
  dispose(): void {
    this.listeners.abort();
  }

  private readPad(dt: number, p: Pose): void {
    if (!this.listening) this.listenForPads();
    if (this.pads === 0) return;
    const pads = typeof navigator !== "undefined" && navigator.getGamepads ? navigator.getGamepads() : [];
    const pad = Array.from(pads).find((g) => g && g.connected);
    if (!pad) return;
    const dead = (v: number | undefined) => (v === undefined || Math.abs(v) < 0.15 ? 0 : v);
    p.depth += -dead(pad.axes[1]) * FAST_ADVANCE_MM_S * dt;
    p.horizontal += dead(pad.axes[2]) * TILT_DEG_S * dt;
    p.vertical += -dead(pad.axes[3]) * TILT_DEG_S * dt;
    const b = (i: number) => !!pad.buttons[i]?.pressed;
    if (b(14)) p.x -= SLIDE_MM_S * dt;
    if (b(15)) p.x += SLIDE_MM_S * dt;
    if (b(12)) p.y += SLIDE_MM_S * dt;
    if (b(13)) p.y -= SLIDE_MM_S * dt;
    if (b(0) && !this.padA) this.toggleSyringe("saline");
    this.padA = b(0);
    // The right trigger presses the plunger as hard as it is pulled (in steps of a tenth, so a
    // resting finger's tremble sends nothing); B presses fully.
    const trigger = Math.round((pad.buttons[7]?.value ?? 0) * 10) / 10;
    const press = b(1) ? 1 : trigger;
    const plunger = press >= 0.1;
    if (plunger !== this.padPlunger || (plunger && press !== this.padPress)) {
      this.padPlunger = plunger;
      this.padPress = press;
      if (!this.plungerKeys) this.out.push(this.padPlungerMessage());
    }
  }

  /** Advances the pose by `dt` seconds of held input; returns what to send now. */
  tick(dt: number, nowMs: number): ClientMessage[] {
    const out = this.out;
    this.out = [];
    if (!this.enabled) return out;
    const p = this.pose;
    const h = this.held;
    const speed = h.shift ? FAST_ADVANCE_MM_S : ADVANCE_MM_S;
    if (h.w) p.depth += speed * dt;
    if (h.s) p.depth -= speed * dt;
    if (h.i) p.vertical += TILT_DEG_S * dt;
    if (h.k) p.vertical -= TILT_DEG_S * dt;
    if (h.j) p.horizontal -= TILT_DEG_S * dt;
    if (h.l) p.horizontal += TILT_DEG_S * dt;
    if (h.arrowleft) p.x -= SLIDE_MM_S * dt;
    if (h.arrowright) p.x += SLIDE_MM_S * dt;
    if (h.arrowup) p.y += SLIDE_MM_S * dt;
    if (h.arrowdown) p.y -= SLIDE_MM_S * dt;
    p.depth += this.wheel;
    p.vertical += this.dragTilt;
    this.wheel = 0;
    this.dragTilt = 0;
    this.readPad(dt, p);
    const s = this.sample;
    if (s && s.in_tissue) p.depth = Math.min(p.depth, s.depth_mm + MAX_LEAD_MM);
    p.depth = Math.max(-60, Math.min(120, p.depth));
    p.vertical = Math.max(-45, Math.min(45, p.vertical));
    p.horizontal = Math.max(-45, Math.min(45, p.horizontal));
    p.x = Math.max(-80, Math.min(80, p.x));
    p.y = Math.max(-120, Math.min(120, p.y));
    const msg = handTarget(p);
    const key = JSON.stringify(msg);
    // Send on change, and twice a second anyway (a new controller's hand follows at once).
    if (key !== this.sent || nowMs - this.sentAt > 500) {
      this.sent = key;
      this.sentAt = nowMs;
      out.push(msg);
    }
    return out;
  }
}

const r3 = (v: number) => Math.round(v * 1000) / 1000;

/** The hand_target for a pose: the tip's target on the axis through the entry point. */
export function handTarget(p: Pose): ClientMessage {
  const d = directionOf(p.vertical, p.horizontal);
  return {
    type: "hand_target",
    position_mm: [r3(p.x + d[0] * p.depth), r3(p.y + d[1] * p.depth), r3(d[2] * p.depth)],
    vertical_deg: r3(p.vertical),
    horizontal_deg: r3(p.horizontal),
    buttons: 0,
  };
}
