import { readFileSync } from "node:fs";
import { join } from "node:path";
import { describe, expect, it } from "vitest";
import { anglesOf, directionOf, interspaceBelowY, layerAt, layerSpans, torsoShape, vertebraY } from "../src/anatomy";
import type { PatientView } from "../src/net/protocol";
import { dimpleMm } from "../src/scene/dimple";
import { spineDepths } from "../src/scene/spine";

/** What /api/patient gives for 70 kg, 1.70 m, 30 years (recorded from the server). */
const average: PatientView = {
  patient: { weight_kg: 70, height_m: 1.7, age_years: 30 },
  scale_factor: 1.187942824188499,
  bmi: 24.221453287197235,
  layers: [
    ["skin", 0.0, 3.563828472565497],
    ["fat", 3.563828472565497, 7.127656945130994],
    ["supraspinous_ligament", 10.69148541769649, 4.751771296753996],
    ["interspinous_ligament", 15.443256714450488, 30.886513428900976],
    ["ligamentum_flavum", 46.32977014335147, 3.563828472565497],
    ["epidural_space", 49.893598615916964, 7.127656945130994],
    ["dura_mater", 57.02125556104796, 17.819142362827485],
    ["cerebrospinal_fluid", 74.84039792387544, 7.127656945130994],
    ["spinal_cord", 81.96805486900644, 9.503542593507992],
    ["bone", 91.47159746251442, 35.63828472565497],
  ].map(([name, top_mm, thickness_mm]) => ({ name: name as string, top_mm: top_mm as number, thickness_mm: thickness_mm as number })),
  dse_mm: 49.893598615916964,
};

describe("the layer geometry from a patient", () => {
  it("stacks the layers without gaps, the epidural space at the DSE", () => {
    const spans = layerSpans(average.layers);
    expect(spans.map((s) => s.name).slice(0, 6)).toEqual(["skin", "fat", "supraspinous_ligament", "interspinous_ligament", "ligamentum_flavum", "epidural_space"]);
    for (let i = 1; i < spans.length; i++) expect(spans[i]!.top_mm).toBeCloseTo(spans[i - 1]!.bottom_mm, 9);
    expect(spans.find((s) => s.name === "epidural_space")!.top_mm).toBeCloseTo(average.dse_mm, 9);
    expect(layerAt(spans, 48)!.name).toBe("ligamentum_flavum");
    expect(layerAt(spans, 52)!.label).toBe("Epidural space");
    expect(layerAt(spans, -1)).toBeNull();
  });

  it("refuses a stack that is not one", () => {
    expect(() => layerSpans([{ name: "skin", top_mm: 0, thickness_mm: 0 }])).toThrow(/skin: top 0 mm, thickness 0 mm is not a layer/);
    expect(() => layerSpans([{ name: "fat", top_mm: 5, thickness_mm: 2 }, { name: "skin", top_mm: 1, thickness_mm: 2 }])).toThrow(/skin starts above/);
  });

  it("decodes the snapshot example's two layers", () => {
    const snap = JSON.parse(readFileSync(join(__dirname, "../../shared-schema/examples/server-snapshot.json"), "utf8"));
    const spans = layerSpans(snap.session.patient.layers);
    expect(spans[1]!.bottom_mm).toBeCloseTo(3.285 + 6.57, 9);
  });

  it("builds the spine at the stack's depths", () => {
    const d = spineDepths(layerSpans(average.layers));
    expect(d.processTip).toBeCloseTo(15.443, 3);
    expect(d.laminaTop).toBeCloseTo(46.33, 2);
    expect(d.canalTop).toBeCloseTo(49.894, 3);
    expect(d.bodyTop).toBeCloseTo(91.47, 2);
  });

  it("shapes an obese patient wider and deeper than a thin one", () => {
    const thin = torsoShape({ ...average, bmi: 17 });
    const obese = torsoShape({ ...average, bmi: 45 });
    expect(obese.halfWidth_mm).toBeGreaterThan(thin.halfWidth_mm * 1.3);
    expect(obese.halfDepth_mm / obese.halfWidth_mm).toBeGreaterThan(thin.halfDepth_mm / thin.halfWidth_mm);
  });
});

describe("the spine convention", () => {
  it("puts L3-L4 at y = 0 and the interspaces 36 mm apart", () => {
    expect(vertebraY("L3")).toBe(18);
    expect(vertebraY("L4")).toBe(-18);
    expect(interspaceBelowY("L3")).toBe(0);
    expect(interspaceBelowY("L2")).toBe(36);
    expect(interspaceBelowY("L4")).toBe(-36);
  });

  it("turns angles into the server's direction and back", () => {
    const d = directionOf(12, 0);
    expect(d[0]).toBeCloseTo(0, 9);
    expect(d[1]).toBeCloseTo(0.2079, 4);
    expect(d[2]).toBeCloseTo(-0.9781, 4);
    const a = anglesOf(directionOf(11, -4));
    expect(a.vertical_deg).toBeCloseTo(11, 9);
    expect(a.horizontal_deg).toBeCloseTo(-4, 9);
  });
});

describe("the skin dimple (eqs. 22-23)", () => {
  it("follows the thesis's worked example", () => {
    // Nodes 2 and 4 of figure 42 are N_cd = 2 from the contact: 1 / (2^2 + 1) = 20 %; nodes 1 and 5 at 4: ~6 %.
    expect(dimpleMm(1, 2, 1, 1)).toBeCloseTo(0.2, 12);
    expect(dimpleMm(1, 4, 1, 1)).toBeCloseTo(1 / 17, 12);
  });

  it("is softer tissue deeper (eq. 23), never deeper than the tip, nothing unpressed", () => {
    expect(dimpleMm(2, 8, 0.5, 4)).toBeCloseTo((2 / 5) / 0.5, 12);
    expect(dimpleMm(2, 0, 0.8, 4)).toBe(2);
    expect(dimpleMm(0, 0, 0.8, 4)).toBe(0);
    expect(dimpleMm(-1, 0, 0.8, 4)).toBe(0);
  });
});
