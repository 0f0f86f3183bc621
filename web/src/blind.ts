//! The blind attempt (issue 17, docs/trainer.md "The blind attempt"): a running session with every
//! scored visual aid off (`Difficulty::level` is then `unaided`) shows only what a real operator
//! has, the patient, the needle, the syringe and its plunger, until the attempt ends; then the
//! summary shows everything. This is the one rule every part of the live trainer asks (`LiveApp`
//! works it out once a frame and hands it on): the HUD, the sounds, the toasts, the camera, the
//! panels below the view. Before a session the set-up's aids decide the idle view, as they did.
//! The session's aids come from the server to every screen of the station, the watchers' too: the
//! trainee could open a watcher beside their own tab.

import type { Cue } from "./audio";
import type { CameraPreset } from "./scene/pose";
import type { LiveSample, TrainerState, VisualAids } from "./net/protocol";
import type { HudLines } from "./trainer";

/** Whether these aids are the unaided level's: every scored aid off (settings.rs's `level`). */
export const unaided = (a: VisualAids): boolean => !a.depth && !a.layers_visible && !a.angles && !a.force_readout;

/**
 * Whether the live screens are blind now: a session runs with every scored aid off. No session
 * (the set-up's idle view) and an ended one (the summary) are never blind.
 */
export function isBlind(aids: VisualAids | null, running: boolean): boolean {
  return running && aids !== null && unaided(aids);
}

/**
 * Whether a sound plays during a blind attempt, each decided (and said why in docs/trainer.md):
 * none does. The puncture's click and the knock on bone are what the hand feels through the
 * stylus, not what an ear hears; the loss of resistance is felt in the plunger; the chime marks
 * a challenge and the dural alarm is the trainer's verdict, neither of which a patient makes.
 */
export const BLIND_CUES: Readonly<Record<Cue, boolean>> = { click: false, bone: false, lor: false, chime: false, dural: false };

export const cuePlays = (cue: Cue, blind: boolean): boolean => !blind || BLIND_CUES[cue];

/** What the dural puncture banner says in a blind attempt: what an operator sees (CSF at the hub), not the tissue's name. */
export const BLIND_DURAL = "Clear fluid drips back from the needle's hub.";

/** What a hidden line of the HUD says in a blind attempt (said so, not left blank). */
export const HIDDEN = "hidden until the summary";

/** The camera presets a blind attempt offers: the section cuts the patient open to show the needle against the laminae. */
export const presetAllowed = (p: CameraPreset, blind: boolean): boolean => !blind || p !== "section";

/**
 * The HUD's trainer lines in a blind attempt: the tool and the bevel's side (a hand sees the hub's
 * notch), the catheter as an eye sees it; no score, no step, no next challenge (each would tick
 * over as the needle reaches a layer), no numbers.
 */
export function blindHudLines(lines: HudLines, s: TrainerState | null): HudLines {
  return {
    score: HIDDEN,
    step: HIDDEN,
    next: HIDDEN,
    nextDetail: "",
    tool: lines.tool,
    bevel: s ? bevelSide(s.bevel_deg) : "—",
    catheter: s ? blindCatheterLine(s) : "—",
  };
}

/** Where the bevel faces, in words only. */
export function bevelSide(deg: number): string {
  const a = Math.abs(((((deg + 180) % 360) + 360) % 360) - 180);
  return a <= 20 ? "facing cephalad" : a >= 160 ? "facing caudad" : a >= 70 && a <= 110 ? "facing lateral" : "oblique";
}

/** The catheter as the operator sees it: threaded or not, the needle out, fixed, blood in it; never how far it lies in the space. */
export function blindCatheterLine(s: TrainerState): string {
  const c = s.catheter;
  if (c.beyond_tip_mm <= 0 && !c.needle_removed && !c.fixed) return "not threaded";
  const parts = ["threaded"];
  if (c.needle_removed) parts.push("needle out");
  if (c.fixed) parts.push("fixed");
  if (c.blood) parts.push("BLOOD");
  return parts.join(" · ");
}

/**
 * The syringe's line in a blind attempt: what it holds, whether the plunger is pressed; no
 * volume, plunger travel or force (each would mark the loss of resistance by number). The drawn
 * syringe keeps what an eye has: the plunger going in as the space takes the saline.
 */
export function blindSyringeLine(s: LiveSample): string {
  if (!s.syringe_fitted) return "not fitted — 1 saline, 9 air";
  const pressed = s.plunger_pressed ? "plunger pressed" : "hold 2 to press";
  return s.syringe ? `${s.syringe.contents} · ${pressed}` : pressed;
}
