import { readFileSync } from "node:fs";
import { join } from "node:path";
import { describe, expect, it, vi } from "vitest";
import { decodeServer, type LiveSample, type ServerMessage } from "../src/net/protocol";
import { Store } from "../src/state/store";
import { Stylus, ADVANCE_MM_S, MAX_LEAD_MM } from "../src/input/stylus";
import { spineGeometry } from "../src/anatomy";
import { CatheterTrack } from "../src/state/catheter";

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

  it("takes the session, its anatomy and the trainer from the server's messages", () => {
    const s = new Store(() => 0);
    const sess = structuredClone(example("server-session.json")) as Extract<ServerMessage, { type: "session" }>;
    sess.session.outcome = "running";
    s.apply(sess);
    expect(s.running).toBe(true);
    expect(s.spine.fromServer).toBe(true);
    expect(s.spine.processes.map((p) => [p.vertebra, p.y_mm, p.marked])).toEqual([
      ["L1", 90, false],
      ["L2", 54, false],
      ["L3", 18, true],
      ["L4", -18, true],
      ["L5", -54, false],
    ]);
    expect(s.spine.slope).toBeCloseTo(Math.tan((12.5 * Math.PI) / 180), 12);
    expect(s.spine.target_y_mm).toBe(0);
    expect(s.aids).toEqual({ depth: true, layers_visible: true, angles: true, force_readout: true });
    s.apply(example("server-trainer.json"));
    expect(s.trainer.state?.points).toBe(1900);
    expect(s.trainer.log.map((e) => e.type)).toEqual(["challenge_completed"]);
    s.apply(example("server-session.json"));
    expect(s.running).toBe(false);
    s.apply(example("server-summary.json"));
    expect(s.trainer.summary?.session).toBe(3);
    expect(s.takeNews().map((n) => n.kind)).toEqual(["session", "trainer", "session", "summary"]);
    // A new session starts afresh.
    const next = structuredClone(sess);
    next.session.id = 4;
    s.apply(next);
    expect(s.trainer.summary).toBeNull();
    expect(s.trainer.log).toEqual([]);
  });

  it("says a page that connects during a session has one (a watcher opened mid-attempt follows it), once", () => {
    const s = new Store();
    const snap = example("server-snapshot.json") as Extract<ServerMessage, { type: "snapshot" }>;
    s.apply(snap);
    expect(s.takeNews().map((n) => (n.kind === "session" ? `${n.kind} ${n.session.id} ${n.session.outcome}` : n.kind))).toEqual([`session ${snap.session?.id} running`]);
    // A fresh snapshot of the same session (the client lagged) is no news.
    s.apply(snap);
    expect(s.takeNews()).toEqual([]);
    // Nor is a snapshot with an ended session.
    const ended = structuredClone(snap);
    ended.session!.id += 1;
    ended.session!.outcome = "ended";
    const t = new Store();
    t.apply(ended);
    expect(t.takeNews()).toEqual([]);
  });

  it("keeps a dural puncture warning for the banner", () => {
    const s = new Store(() => 0);
    s.apply(example("server-snapshot.json"));
    expect(s.trainer.state?.mode).toBe("needle_insertion");
    const m = structuredClone(example("server-trainer.json")) as Extract<ServerMessage, { type: "trainer" }>;
    m.event = { type: "warning", t_ns: 5, warning: "dural_puncture", text: "Dural puncture: stop and withdraw." };
    s.apply(m);
    expect(s.trainer.dural).toBe("Dural puncture: stop and withdraw.");
  });
});

describe("the catheter's track", () => {
  it("keeps the catheter's tip where the needle's was when it came out, as the needle is withdrawn", () => {
    const c = new CatheterTrack();
    const base = (example("server-state.json") as Extract<ServerMessage, { type: "state" }>).sample;
    const at = (depth: number): LiveSample => ({ ...base, in_tissue: true, tool: "tuohy", tip_mm: [0, 0, -depth], direction: [0, 0, -1], depth_mm: depth });
    expect(c.update(at(50), 0)).toBeNull();
    expect(c.update(at(50), 10)).toEqual({ from: [0, 0, 25], to: [0, 0, -60] });
    // The needle comes back 20 mm over the catheter: the catheter stays.
    expect(c.update(at(30), 10)).toEqual({ from: [0, 0, 25], to: [0, 0, -60] });
    expect(c.update(null, 0)).toBeNull();
  });
});

describe("the spine geometry", () => {
  it("falls back to the constants before a session", () => {
    const g = spineGeometry(null);
    expect(g.fromServer).toBe(false);
    expect(g.processes.map((p) => p.y_mm)).toEqual([90, 54, 18, -18, -54]);
    expect(g.interspaces.find((i) => i.name === "L3-L4")?.y_mm).toBe(0);
    expect(g.markers.map((m) => m.vertebra)).toEqual(["L3", "L4"]);
    expect(g.bones).toEqual([]);
  });

  it("carries the anatomy's bones, and none for a recording made before the spine", () => {
    const sn = example("server-snapshot.json") as Extract<ServerMessage, { type: "snapshot" }>;
    const a = sn.anatomy!;
    const piece = { bone: "vertebral_body" as const, vertebra: "L4", shape: { kind: "capsule" as const, a_mm: [0, -20, -70] as [number, number, number], b_mm: [0, -40, -70] as [number, number, number], radius_mm: 20 } };
    expect(spineGeometry({ ...a, bones: [piece] }).bones).toEqual([piece]);
    const old = { ...a } as Partial<typeof a>;
    delete old.bones;
    expect(spineGeometry(old as typeof a).bones).toEqual([]);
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

  it("never leads the tip by more than a hand would push, and fits a saline syringe on 1", () => {
    const st = new Stylus();
    st.sample = { ...(example("server-state.json") as Extract<ServerMessage, { type: "state" }>).sample, depth_mm: 20, syringe_fitted: false };
    st.pose.depth = 40;
    st.keyDown("1", false, false);
    const out = st.tick(0.01, 0);
    expect(st.pose.depth).toBe(20 + MAX_LEAD_MM);
    expect(out[0]).toEqual({ type: "set_syringe", fitted: true, contents: "saline" });
    st.keyDown(" ", false, false);
    st.releaseAll();
    expect(st.tick(0.01, 10).filter((m) => m.type === "set_plunger")).toEqual([
      { type: "set_plunger", pressed: true },
      { type: "set_plunger", pressed: false },
    ]);
  });

  it("presses the plunger as hard as the gamepad's trigger is pulled, in tenths", () => {
    const target = new EventTarget();
    const buttons = Array.from({ length: 16 }, () => ({ pressed: false, value: 0 }));
    const pad = { connected: true, axes: [0, 0, 0, 0], buttons };
    vi.stubGlobal("window", target);
    vi.stubGlobal("navigator", { getGamepads: () => [pad] });
    try {
      const st = new Stylus();
      st.tick(0.01, 0); // listens for pads
      target.dispatchEvent(new Event("gamepadconnected"));
      // The pad is read during a tick; what it asks goes with the next.
      const plunger = (ms: number) => [...st.tick(0.01, ms), ...st.tick(0.01, ms + 5)].filter((m) => m.type === "set_plunger");
      buttons[7] = { pressed: true, value: 0.47 };
      expect(plunger(10)).toEqual([{ type: "set_plunger", pressed: true, press: 0.5 }]);
      buttons[7] = { pressed: true, value: 0.52 }; // the same tenth: nothing
      expect(plunger(20)).toEqual([]);
      buttons[7] = { pressed: true, value: 1 };
      expect(plunger(30)).toEqual([{ type: "set_plunger", pressed: true }]);
      buttons[7] = { pressed: false, value: 0.04 };
      expect(plunger(40)).toEqual([{ type: "set_plunger", pressed: false }]);
    } finally {
      vi.unstubAllGlobals();
    }
  });

  it("fits an air syringe on 9, and either key takes a fitted syringe off", () => {
    const st = new Stylus();
    const sample = (example("server-state.json") as Extract<ServerMessage, { type: "state" }>).sample;
    st.sample = { ...sample, syringe_fitted: false };
    st.keyDown("9", false, false);
    expect(st.tick(0.01, 0)[0]).toEqual({ type: "set_syringe", fitted: true, contents: "air" });
    st.keyUp("9", false);
    st.sample = { ...sample, syringe_fitted: true };
    st.keyDown("9", false, false);
    expect(st.tick(0.01, 10)[0]).toEqual({ type: "set_syringe", fitted: false });
    st.keyUp("9", false);
    st.keyDown("1", false, false);
    expect(st.tick(0.01, 20)[0]).toEqual({ type: "set_syringe", fitted: false });
  });
});
