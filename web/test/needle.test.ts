import { readFileSync } from "node:fs";
import { join } from "node:path";
import { describe, expect, it } from "vitest";
import { SHAFT_MM } from "../src/anatomy";
import { decodeServer, type LiveSample, type SyringeState } from "../src/net/protocol";
import type { Frame } from "../src/scene/layer";
import { NeedleLayer } from "../src/scene/needle";

const decoded = decodeServer(readFileSync(join(__dirname, "../../shared-schema/examples/server-state.json"), "utf8"));
if (!decoded.ok || !decoded.known || decoded.message.type !== "state") throw new Error("server-state.json did not decode");
const base: LiveSample = { ...decoded.message.sample, tool: "tuohy", syringe_fitted: true };
const frame = (sample: LiveSample): Frame => ({ sample, spans: [], track: null, aids: { seeThrough: true, layers: true, trail: true, labels: true }, trainer: null, t: 0 });
const syringe = (over: Partial<SyringeState>): SyringeState => ({ contents: "saline", pressure_kpa: 0, plunger_mm: 0, barrel_ml: 4, force_n: 0, injected_ml: 0, ...over });
/** mL per mm of the real barrel's 14.5 mm bore. */
const ML_PER_MM = (Math.PI * 0.25 * 14.5 * 14.5) / 1000;

describe("the drawn syringe", () => {
  it("fills the barrel to the stopper with what it holds, by volume over the bore", () => {
    const n = new NeedleLayer();
    n.update(frame({ ...base, syringe: syringe({}) }));
    const full = n.syringeDrawn();
    expect(full.visible).toBe(true);
    expect(full.air).toBe(false);
    expect(full.contents_mm).toBeCloseTo(4 / ML_PER_MM, 6); // 24.2 mm of a 4 mL fill
    // 1.2 mL gone into the space: the contents 7.3 mm shorter, the stopper 7.3 mm further in.
    n.update(frame({ ...base, syringe: syringe({ barrel_ml: 2.8, plunger_mm: 1.2 / ML_PER_MM, injected_ml: 1.2 }) }));
    const after = n.syringeDrawn();
    expect(full.contents_mm - after.contents_mm).toBeCloseTo(1.2 / ML_PER_MM, 6);
    expect(full.stopper_z_mm - after.stopper_z_mm).toBeCloseTo(1.2 / ML_PER_MM, 6);
    expect(after.stopper_z_mm).toBeGreaterThan(SHAFT_MM);
  });

  it("draws air as air, compressed as it is, and no syringe when none is fitted", () => {
    const n = new NeedleLayer();
    n.update(frame({ ...base, syringe: syringe({ contents: "air", barrel_ml: 2.3, plunger_mm: 10.3, pressure_kpa: 73 }) }));
    const air = n.syringeDrawn();
    expect(air.air).toBe(true);
    expect(air.contents_mm).toBeCloseTo(2.3 / ML_PER_MM, 6);
    n.update(frame({ ...base, syringe_fitted: false, syringe: undefined }));
    expect(n.syringeDrawn().visible).toBe(false);
  });

  it("animates the old way for a recording made before the physical syringe", () => {
    const n = new NeedleLayer();
    n.update(frame({ ...base, syringe: undefined, plunger_pressed: true, pressure_kpa: 40 }));
    expect(n.animating()).toBe(true);
    expect(n.syringeDrawn().contents_mm).toBe(40);
  });
});
