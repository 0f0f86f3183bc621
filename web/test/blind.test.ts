import { describe, expect, it } from "vitest";
import { BLIND_CUES, bevelSide, blindCatheterLine, blindHudLines, blindSyringeLine, cuePlays, isBlind, presetAllowed, unaided } from "../src/blind";
import type { LiveSample, TrainerState, VisualAids } from "../src/net/protocol";
import { hudLines } from "../src/trainer";

const aids = (on: boolean): VisualAids => ({ depth: on, layers_visible: on, angles: on, force_readout: on });

describe("the blind rule", () => {
  it("is blind only while a session runs with every scored aid off (settings.rs's unaided level)", () => {
    expect(unaided(aids(false))).toBe(true);
    for (const k of Object.keys(aids(false)) as Array<keyof VisualAids>) {
      const one = { ...aids(false), [k]: true };
      expect(unaided(one), k).toBe(false);
      expect(isBlind(one, true), k).toBe(false);
    }
    expect(isBlind(aids(false), true)).toBe(true);
    // The summary (the session ended) and the idle set-up (no session) show everything.
    expect(isBlind(aids(false), false)).toBe(false);
    expect(isBlind(null, true)).toBe(false);
  });

  it("plays no sound in a blind attempt, and every sound otherwise", () => {
    for (const c of Object.keys(BLIND_CUES) as Array<keyof typeof BLIND_CUES>) {
      expect(cuePlays(c, true), c).toBe(false);
      expect(cuePlays(c, false), c).toBe(true);
    }
  });

  it("offers no section camera in a blind attempt", () => {
    expect(presetAllowed("section", true)).toBe(false);
    expect(presetAllowed("trainee", true)).toBe(true);
    expect(presetAllowed("lateral", true)).toBe(true);
    expect(presetAllowed("section", false)).toBe(true);
  });

  const state: TrainerState = {
    bevel_deg: 90,
    catheter: { beyond_tip_mm: 12, blood: true, fixed: false, in_space_mm: 4, needle_removed: true },
    mark_mm: null,
    mode: "needle_insertion",
    next_challenge: { id: "achieve_epidural_space", name: "Achieve epidural space (ES)", description: "Reach the epidural space.", points: 500 },
    points: 350,
    score: 350,
    step: "epidural_insertion",
    swab_coverage: 0,
    tool: "tuohy",
  };

  it("words the HUD's trainer lines without a score, a step, a challenge or a number", () => {
    const l = blindHudLines(hudLines(state, true), state);
    expect(l).toEqual({
      score: "hidden until the summary",
      step: "hidden until the summary",
      next: "hidden until the summary",
      nextDetail: "",
      tool: "Tuohy needle",
      bevel: "facing lateral",
      catheter: "threaded · needle out · BLOOD",
    });
    expect(JSON.stringify(l)).not.toMatch(/\d/);
    expect(bevelSide(0)).toBe("facing cephalad");
    expect(bevelSide(-180)).toBe("facing caudad");
    expect(bevelSide(45)).toBe("oblique");
    expect(blindCatheterLine({ ...state, catheter: { beyond_tip_mm: 0, blood: false, fixed: false, in_space_mm: 0, needle_removed: false } })).toBe("not threaded");
  });

  it("words the syringe by what it holds and the plunger, not by volume, travel or force", () => {
    const s = {
      syringe_fitted: true,
      plunger_pressed: true,
      syringe: { contents: "saline", pressure_kpa: 2, plunger_mm: 6.5, barrel_ml: 1.2, force_n: 0.4, injected_ml: 2.1 },
    } as LiveSample;
    expect(blindSyringeLine(s)).toBe("saline · plunger pressed");
    expect(blindSyringeLine({ ...s, plunger_pressed: false })).toBe("saline · hold 2 to press");
    expect(blindSyringeLine({ ...s, syringe_fitted: false })).toBe("not fitted — 1 saline, 9 air");
  });
});
