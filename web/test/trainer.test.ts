import { readFileSync } from "node:fs";
import { join } from "node:path";
import { describe, expect, it } from "vitest";
import { decodeServer, type ServerMessage, type TrainerState } from "../src/net/protocol";
import { aidsOn, bevelLine, catheterLine, challengeRows, checkRows, eventToast, hudLines, metricRows, scoreLine, standingRows, statusLines } from "../src/trainer";

const example = <T extends ServerMessage["type"]>(f: string, type: T): Extract<ServerMessage, { type: T }> => {
  const d = decodeServer(readFileSync(join(__dirname, "../../shared-schema/examples", f), "utf8"));
  if (!d.ok || !d.known || d.message.type !== type) throw new Error(`${f} did not decode as ${type}`);
  return d.message as Extract<ServerMessage, { type: T }>;
};

describe("the HUD's trainer lines", () => {
  const st = example("server-trainer.json", "trainer").state;

  it("say what the server's state says", () => {
    expect(hudLines(st, true)).toEqual({
      score: "1,900",
      step: "Every step done",
      next: "—",
      nextDetail: "",
      tool: "Tuohy needle",
      bevel: "90° (lateral)",
      catheter: "not threaded",
    });
    const mid: TrainerState = {
      ...st,
      step: "epidural_insertion",
      next_challenge: { id: "achieve_epidural_space", name: "Achieve epidural space (ES)", description: "Reach the epidural space.", points: 500 },
      score: 350,
    };
    const l = hudLines(mid, true);
    expect([l.score, l.step, l.next, l.nextDetail]).toEqual(["350", "Epidural needle insertion", "Achieve epidural space (ES) (+500)", "Reach the epidural space."]);
  });

  it("are honest without a trainer state", () => {
    expect(hudLines(null, true).step).toBe("waiting for the trainer");
    expect(hudLines(null, false).step).toBe("No attempt running");
  });

  it("word the bevel and the catheter", () => {
    expect(bevelLine(0)).toBe("0° (cephalad)");
    expect(bevelLine(-90)).toBe("-90° (lateral)");
    expect(bevelLine(270)).toBe("-90° (lateral)");
    expect(bevelLine(180)).toBe("-180° (caudad)");
    expect(bevelLine(45)).toBe("45° (oblique)");
    const c = { ...st, catheter: { beyond_tip_mm: 42.4, in_space_mm: 38, blood: true, needle_removed: true, fixed: true } };
    expect(catheterLine(c)).toBe("42 mm past the tip · 38 mm in the space · needle out · fixed · BLOOD");
  });

  it("make calm toasts of the events", () => {
    expect(eventToast({ type: "challenge_completed", t_ns: 1, id: "reach_skin", name: "Reach skin tissue", points: 50 })).toEqual({ text: "✓ Reach skin tissue +50", tone: "ok" });
    expect(eventToast({ type: "challenge_failed", t_ns: 1, id: "pressure_flavum", name: "Measure LF pressure (kPa)", reason: "no pressure check in the flavum" })).toEqual({
      text: "✗ Measure LF pressure (kPa): no pressure check in the flavum",
      tone: "bad",
    });
    expect(eventToast({ type: "step_changed", t_ns: 1, step: "catheter" })).toEqual({ text: "Next step: Catheter", tone: "info" });
    expect(eventToast({ type: "warning", t_ns: 1, warning: "bone_contact", text: "Bone: withdraw and redirect." })?.tone).toBe("warn");
  });
});

describe("the summary's rows", () => {
  const m = example("server-summary.json", "summary");

  it("list the challenges with their points, completed first", () => {
    const rows = challengeRows(m.summary);
    expect(rows.length).toBe(10);
    expect(rows[8]).toEqual({ id: "achieve_epidural_space", status: "done", text: "Achieve epidural space (ES) (+500)", detail: "at 7.9 s" });
    const withFail = { ...m.summary, failed: [{ id: "pressure_flavum", name: "Measure LF pressure (kPa)", step: "epidural_insertion" as const, points: 200, t_s: 7.1, reason: "no check" }], missed: [{ id: "fix", name: "Fix the catheter", step: "catheter" as const, points: 100, t_s: null, reason: null }] };
    expect(challengeRows(withFail).slice(-2)).toEqual([
      { id: "pressure_flavum", status: "failed", text: "Measure LF pressure (kPa) (0 of 200)", detail: "no check, at 7.1 s" },
      { id: "fix", status: "missed", text: "Fix the catheter (100 missed)", detail: "" },
    ]);
    // A paramedian attempt lists the challenges its path cannot complete, last; an old summary has none.
    const reason = "not applicable on the paramedian approach: the path does not cross the ligament it names";
    const paramedian = { ...m.summary, not_applicable: [{ id: "reach_interspinous", name: "Reach interspinous ligament (ISL)", step: "epidural_insertion" as const, points: 200, t_s: null, reason }] };
    expect(challengeRows(paramedian).at(-1)).toEqual({ id: "reach_interspinous", status: "not_applicable", text: "Reach interspinous ligament (ISL) (not applicable)", detail: reason });
    expect(challengeRows(m.summary).some((r) => r.status === "not_applicable")).toBe(false);
  });

  it("word the score, the metrics, the aids and the standing", () => {
    expect(scoreLine(m.summary)).toBe("1,900 points × 1.00 = 1,900");
    expect(scoreLine({ ...m.summary, outcome: "dural_puncture", score: 0 })).toBe("1,900 points × 1.00 = 0 (0 after a dural puncture)");
    const rows = Object.fromEntries(metricRows(m.summary.metrics));
    expect(rows).toMatchObject({
      "Time to the epidural space": "7.1 s",
      "Pressure checks": "4 (intermittent probing)",
      "Overshoot past the space's top": "3.6 mm",
      "Bone contacts": "0",
      "Redirections": "0",
      "Entry from the midline": "0.0 mm",
      "Entry from the interspace": "0.0 mm",
      "Vertical angle at the skin": "12.5° (within 10–15°)",
      "Horizontal angle at the skin": "0.0° (0.0° from 0°)",
      "Peak force": "12.25 N",
      "Duration": "9.0 s",
    });
    expect(Object.fromEntries(metricRows({ ...m.summary.metrics, time_to_epidural_s: null, vertical_deg: null }))).toMatchObject({ "Time to the epidural space": "not reached", "Vertical angle at the skin": "—" });
    // Each pressure check a row of its own: the space's check met a force that fell away.
    const check = { t_s: 6.2, held_s: 0.8, layer: "ligamentum_flavum", depth_mm: 46.1, advanced_mm: 0, peak_force_n: 11.84, end_force_n: 11.6 };
    const checks = [check, { ...check, t_s: 7.3, layer: "epidural_space", advanced_mm: 2.4, peak_force_n: 11.7, end_force_n: 2.31 }];
    expect(checkRows({ ...m.summary.metrics, checks })).toEqual({
      rows: [
        { n: 1, at: "6.2 s", where: "ligamentum flavum", how: "at a stop", held: "0.8 s", plunger: "11.8 N → 11.6 N" },
        { n: 2, at: "7.3 s", where: "epidural space", how: "advancing 2.4 mm", held: "0.8 s", plunger: "11.7 N → 2.3 N" },
      ],
      more: 0,
    });
    // The metrics' column keeps the count alone.
    expect(metricRows({ ...m.summary.metrics, checks }).some(([k]) => /check \d/.test(k))).toBe(false);
    // A summary stored before the checks were kept lists none; past twelve, the rest are counted.
    expect(checkRows({ ...m.summary.metrics, checks: undefined as never })).toEqual({ rows: [], more: 0 });
    const many = checkRows({ ...m.summary.metrics, checks: Array(15).fill(check) });
    expect([many.rows.length, many.more, many.rows[11]?.n]).toEqual([12, 3, 12]);
    expect(aidsOn(m.summary.aids)).toEqual(["depth readout", "tissue layers drawn", "angle readout", "force readout and plot"]);
    expect(aidsOn({ depth: false, layers_visible: true, angles: false, force_readout: false })).toEqual(["tissue layers drawn"]);
    expect(statusLines(m.status)).toEqual({ title: "Novice; for Resident: 5 attempts at any level (now 1); 1 clean in a row", badges: ["First success", "First epidural without touching bone"] });
    // The points are not the standing: a huge total changes nothing.
    expect(statusLines({ ...m.status, total_score: 1e9 }).title).toBe(statusLines(m.status).title);
    const master = { ...m.status, title: "Master", rank: 4, next_title: null, clean_streak: 0, badges: [{ badge: "competent_unaided" as const, attempt: 7 }] };
    expect(statusLines(master)).toEqual({ title: "Master", badges: ["Competent, unaided (CUSUM)"] });
    expect(standingRows(m.status)).toEqual([
      ["guided", "1", "not yet", "100 % of 1", "0.00", "0.00"],
      ["reduced", "0", "not yet", "—", "—", "—"],
      ["unaided", "0", "not yet", "—", "—", "—"],
    ]);
  });
});
