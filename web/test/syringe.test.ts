import { readFileSync } from "node:fs";
import { join } from "node:path";
import { describe, expect, it } from "vitest";
import { syringeLine } from "../src/hud/hud";
import { decodeServer, type LiveSample, type SyringeState } from "../src/net/protocol";
import { decodeMessages, SAMPLE_TOPIC, type RawMessage } from "../src/playback/recording";
import { gaugeReading } from "../src/state/store";

const decoded = decodeServer(readFileSync(join(__dirname, "../../shared-schema/examples/server-state.json"), "utf8"));
if (!decoded.ok || !decoded.known || decoded.message.type !== "state") throw new Error("server-state.json did not decode");
const base = decoded.message.sample;
const pressing = (syringe: SyringeState | undefined, pressure_kpa: number | null): LiveSample => ({ ...base, in_tissue: true, syringe_fitted: true, plunger_pressed: true, pressure_kpa, syringe });
const barrel = (pressure_kpa: number): SyringeState => ({ contents: "saline", pressure_kpa, plunger_mm: 0.1, barrel_ml: 3.98, force_n: pressure_kpa * 0.1651, injected_ml: 0.02 });

describe("the gauge with the physical syringe", () => {
  it("reads the barrel, not the thesis's tissue gauge, and calls a fall to half the peak a loss", () => {
    // A thumb's full press in a ligament: the barrel holds 73 kPa whatever the ligament's own 47.
    const firm = gaugeReading(pressing(barrel(73), 47), 73)!;
    expect(firm.kpa).toBe(73);
    expect(firm.lor).toBe(false);
    // In the space the barrel falls to 20 kPa under the same press: above the thesis gauge's
    // 12 kPa floor, yet a loss (the barrel reads the thumb, not the tissue).
    expect(gaugeReading(pressing(barrel(20), 8.5), 73)!.lor).toBe(true);
    // A false loss's third leaves it standing.
    expect(gaugeReading(pressing(barrel(50), 30), 73)!.lor).toBe(false);
    // A recording made before the physical syringe: the tissue gauge and its floor as before.
    expect(gaugeReading(pressing(undefined, 20), 47)!.lor).toBe(false);
    expect(gaugeReading(pressing(undefined, 8.5), 47)!.lor).toBe(true);
    // The plunger up: no reading.
    expect(gaugeReading({ ...pressing(barrel(73), 47), plunger_pressed: false }, 73)).toBeNull();
  });

  it("says what the syringe holds and where the plunger is", () => {
    expect(syringeLine({ ...base, syringe_fitted: false })).toBe("not fitted — 1 saline, 9 air");
    expect(syringeLine(pressing({ ...barrel(73), contents: "air", barrel_ml: 2.31, plunger_mm: 10.24, force_n: 12.05 }, 47))).toBe("air 2.3 mL · plunger 10.2 mm, 12.1 N");
  });
});

describe("a recording's syringe", () => {
  const enc = new TextEncoder();
  const recorded = (s: Partial<LiveSample>) => ({ tick: 1, in_tissue: true, tip_mm: [0, 0, -30], depth_mm: 30, layer: "ligamentum_flavum", stage: "pre", axial_n: 5, model_force_n: [0, 0, 5], pressure_kpa: 47, buttons: 0, syringe_fitted: true, plunger_pressed: true, tool: "tuohy", safety_gain: 1, input: { rotation_xyzw: [0, 0, 0, 1] }, ...s });
  const msg = (t_ns: bigint, s: object): RawMessage => ({ topic: SAMPLE_TOPIC, logTimeNs: t_ns, data: enc.encode(JSON.stringify(s)) });

  it("comes back as it was recorded, air and all, and the gauge column is the barrel's", () => {
    const air = { ...barrel(73), contents: "air" as const, barrel_ml: 2.3125, plunger_mm: 10.25 };
    const d = decodeMessages([msg(1_000_000n, recorded({ syringe: air })), msg(2_000_000n, recorded({ syringe_fitted: false, plunger_pressed: false, pressure_kpa: null }))], 0n);
    const b = d.block;
    expect(b.n).toBe(2);
    expect(b.pressure_kpa[0]).toBe(73);
    const cols = b.syringe;
    expect(Array.from(cols.subarray(0, 5))).toEqual([73, 10.25, 2.3125, Math.fround(73 * 0.1651), Math.fround(0.02)]);
    expect(Number.isNaN(cols[5]!)).toBe(true);
  });

  it("is absent from a recording made before it, which draws as it did", () => {
    const d = decodeMessages([msg(1_000_000n, recorded({}))], 0n);
    expect(d.block.pressure_kpa[0]).toBe(47);
    expect(Number.isNaN(d.block.syringe[0]!)).toBe(true);
  });
});
