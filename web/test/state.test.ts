import { readFileSync } from "node:fs";
import { join } from "node:path";
import { describe, expect, it } from "vitest";
import { decodeServer, type LiveSample, type ServerMessage } from "../src/net/protocol";
import { Store } from "../src/state/store";
import { Stylus, ADVANCE_MM_S, MAX_LEAD_MM } from "../src/input/stylus";
import { emptyTrainer, readTrainer } from "../src/trainer";

const example = (f: string): ServerMessage => {
  const d = decodeServer(readFileSync(join(__dirname, "../../shared-schema/examples", f), "utf8"));
  if (!d.ok || !d.known) throw new Error(`${f} did not decode`);
  return d.message;
};

const state = (over: Partial<LiveSample>): ServerMessage => {
  const m = structuredClone(example("server-state.json")) as Extract<ServerMessage, { type: "state" }>;
  m.sample = { ...m.sample, ...over };
  m.recent = { t0: m.sample.time, dt_ms: [0], depth_mm: [m.sample.depth_mm], force_n: [m.sample.force.axial_n], pressure_kpa: [m.sample.pressure_kpa ?? 0] };
  return m;
};

describe("the store", () => {
  it("takes the session's layers from a snapshot and the sample from a state frame", () => {
    let t = 0;
    const s = new Store(() => t);
    s.setLink({ kind: "open", role: "control" });
    s.apply(example("server-welcome.json"));
    s.apply(example("server-snapshot.json"));
    expect(s.running).toBe(true);
    expect(s.spans.map((l) => l.name)).toEqual(["skin", "fat"]);
    s.apply(example("server-state.json"));
    expect(s.sample?.layer).toBe("interspinous_ligament");
    // 24.96, 24.98, 25.00 mm at 7.59-7.60 N: within 0.05 mm and 0.05 N of each other, thinned to one point.
    expect(s.forceDepth.length).toBe(1);
    expect(s.staleFor()).toBeNull();
    t = 800;
    expect(s.staleFor()).toBeCloseTo(0.8, 9);
  });

  it("shows the loss of resistance when the pressure falls to half the track's peak", () => {
    const s = new Store(() => 0);
    s.apply(state({ plunger_pressed: true, pressure_kpa: 40, layer: "ligamentum_flavum" }));
    expect(s.gauge()).toEqual({ kpa: 40, peak: 40, lor: false });
    s.apply(state({ plunger_pressed: true, pressure_kpa: 8.5, layer: "epidural_space" }));
    expect(s.gauge()).toEqual({ kpa: 8.5, peak: 40, lor: true });
    s.apply(state({ plunger_pressed: false, pressure_kpa: null }));
    expect(s.gauge()).toBeNull();
  });

  it("does not call a softer ligament after a harder one a loss", () => {
    const s = new Store(() => 0);
    s.apply(state({ plunger_pressed: true, pressure_kpa: 38, layer: "supraspinous_ligament" }));
    s.apply(state({ plunger_pressed: true, pressure_kpa: 15, layer: "interspinous_ligament" }));
    expect(s.gauge()?.lor).toBe(false);
  });

  it("does not call fat's low pressure a loss (no ligament peak yet)", () => {
    const s = new Store(() => 0);
    s.apply(state({ plunger_pressed: true, pressure_kpa: 6, layer: "fat" }));
    s.apply(state({ plunger_pressed: true, pressure_kpa: 2, layer: "fat" }));
    expect(s.gauge()?.lor).toBe(false);
  });

  it("records the layers entered in order and says when the loop is unwell", () => {
    let t = 0;
    const s = new Store(() => t);
    const ev = example("server-event.json") as Extract<ServerMessage, { type: "event" }>;
    for (const layer of ["skin", "fat", "supraspinous_ligament"]) s.apply({ type: "event", event: { ...ev.event, kind: "entered_layer", layer } });
    expect(s.entered).toEqual(["skin", "fat", "supraspinous_ligament"]);
    const st = state({}) as Extract<ServerMessage, { type: "state" }>;
    s.apply({ ...st, health: { ...st.health, late_ticks: 0 } });
    t = 1000;
    s.apply({ ...st, health: { ...st.health, late_ticks: 400 } });
    expect(s.loopProblem()).toBe("400 late servo ticks a second");
  });

  it("passes a trainer's challenge from an unknown message or event kind to the news", () => {
    const s = new Store(() => 0);
    s.applyUnknown({ type: "challenge", challenge: { id: "reach_epidural_space", title: "Reach the epidural space", points: 100, status: "completed" } });
    const ev = example("server-event.json") as Extract<ServerMessage, { type: "event" }>;
    s.apply({ type: "event", event: { ...ev.event, kind: "challenge_failed" as never, detail: "perforate_dura" } });
    expect(s.trainer.seen).toBe(true);
    expect(s.trainer.challenges.map((c) => [c.id, c.status])).toEqual([
      ["reach_epidural_space", "done"],
      ["perforate_dura", "failed"],
    ]);
    expect(s.takeNews().map((n) => n.kind)).toEqual(["trainer", "trainer"]);
  });
});

describe("the trainer reader", () => {
  it("reads progress and a summary in the shapes trainer.ts lists", () => {
    const t = emptyTrainer();
    expect(readTrainer(t, { type: "trainer", score: 350, step: "epidural_needle_insertion", next_challenge: "reach_interspinous_ligament" })).toEqual({ kind: "progress" });
    expect([t.score, t.step, t.next]).toEqual([350, "Epidural needle insertion", "Reach interspinous ligament"]);
    readTrainer(t, { type: "summary", summary: { score: 900, challenges: [{ name: "reach_epidural_space", done: true }, { name: "measure_pressure_flavum", done: false }], metrics: { overshoot_mm: 1.234, bone_contacts: 0 } } });
    expect(t.summary?.challenges.map((c) => c.status)).toEqual(["done", "missed"]);
    expect(t.summary?.metrics).toEqual([{ name: "Overshoot mm", value: "1.23" }, { name: "Bone contacts", value: "0" }]);
    expect(readTrainer(t, { type: "nonsense" })).toBeNull();
  });
});

describe("the simulated stylus", () => {
  it("advances at its speed while W is held, and sends on change", () => {
    const st = new Stylus();
    st.keyDown("w", false, false);
    let sent = 0;
    for (let i = 0; i < 100; i++) sent += st.tick(0.01, i * 10).length;
    expect(st.pose.depth).toBeCloseTo(-15 + ADVANCE_MM_S, 6);
    expect(sent).toBe(100);
    st.keyUp("w", false);
    expect(st.tick(0.01, 1001)).toEqual([]);
  });

  it("never leads the tip by more than a hand would push, and fits the syringe on 1", () => {
    const st = new Stylus();
    st.sample = { ...(example("server-state.json") as Extract<ServerMessage, { type: "state" }>).sample, depth_mm: 20, syringe_fitted: false };
    st.pose.depth = 40;
    st.keyDown("1", false, false);
    const out = st.tick(0.01, 0);
    expect(st.pose.depth).toBe(20 + MAX_LEAD_MM);
    expect(out[0]).toEqual({ type: "set_syringe", fitted: true });
    st.keyDown(" ", false, false);
    st.releaseAll();
    expect(st.tick(0.01, 10).filter((m) => m.type === "set_plunger")).toEqual([
      { type: "set_plunger", pressed: true },
      { type: "set_plunger", pressed: false },
    ]);
  });
});
