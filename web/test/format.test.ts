import { describe, expect, it } from "vitest";
import * as fmt from "../src/hud/format";
import { PRESETS, RANDOM_RANGES, randomPatient } from "../src/setup";

describe("the HUD's formatting", () => {
  it("writes depths, forces and pressures with units and fixed decimals", () => {
    expect(fmt.depth(23.456)).toBe("23.5 mm");
    expect(fmt.depth(-2)).toBe("0.0 mm");
    expect(fmt.depth(Number.NaN)).toBe("—");
    expect(fmt.force(7.6)).toBe("7.60 N");
    expect(fmt.force(12.13)).toBe("12.1 N");
    expect(fmt.pressure(18.24)).toBe("18.2 kPa");
    expect(fmt.pressure(null)).toBe("—");
  });

  it("signs angles and judges them against the target", () => {
    expect(fmt.angle(12)).toBe("+12.0°");
    expect(fmt.angle(-3.26)).toBe("−3.3°");
    expect(fmt.angle(0.01)).toBe("0.0°");
    expect(fmt.verdict(12, [10, 15])).toBe("on");
    expect(fmt.verdict(8, [10, 15])).toBe("near");
    expect(fmt.verdict(20, [10, 15])).toBe("off");
    expect(fmt.targetRange([10, 15])).toBe("target 10–15°");
  });

  it("names the tissue, the time, the score and vectors", () => {
    expect(fmt.tissue("ligamentum_flavum", true)).toBe("Ligamentum flavum");
    expect(fmt.tissue("ligamentum_flavum", false)).toBe("Outside the patient");
    expect(fmt.tissue("new_layer", true)).toBe("New layer");
    expect(fmt.clock(65.31)).toBe("1:05.3");
    expect(fmt.score(1250)).toBe("1,250");
    expect(fmt.score(null)).toBe("—");
    expect(fmt.vec3([0, -1.58, 7.43], "N")).toBe("(0.00, −1.58, 7.43) N");
    expect(fmt.vec3([-0.001, 0, 0], "N")).toBe("(0.00, 0.00, 0.00) N");
  });
});


describe("the patient presets", () => {
  it("are the thesis's thin and obese patients and an average one", () => {
    expect(PRESETS.thin).toEqual({ weight_kg: 58.2, height_m: 1.72, age_years: 19 });
    expect(PRESETS.obese).toEqual({ weight_kg: 119.5, height_m: 1.56, age_years: 34 });
  });
  it("draw a random patient within the population's ranges", () => {
    let x = 0;
    const rand = () => ((x = (x * 9301 + 49297) % 233280) / 233280);
    for (let i = 0; i < 200; i++) {
      const p = randomPatient(rand);
      expect(p.weight_kg).toBeGreaterThanOrEqual(RANDOM_RANGES.weight_kg[0]);
      expect(p.weight_kg).toBeLessThanOrEqual(RANDOM_RANGES.weight_kg[1]);
      expect(p.height_m).toBeGreaterThanOrEqual(RANDOM_RANGES.height_m[0]);
      expect(p.height_m).toBeLessThanOrEqual(RANDOM_RANGES.height_m[1]);
      expect(p.age_years).toBeGreaterThanOrEqual(RANDOM_RANGES.age_years[0]);
      expect(p.age_years).toBeLessThanOrEqual(RANDOM_RANGES.age_years[1]);
    }
    expect(randomPatient(() => 0)).toEqual({ weight_kg: 50, height_m: 1.5, age_years: 18 });
  });
});
