// The player's data: an MCAP recording written here with @mcap/core's writer (the channels and the
// sample fields of gateway/crates/server/src/recording.rs; chunks stored, or as zstd frames of raw
// blocks), loaded through the indexed reader over a fake fetch that answers Range requests as the
// server does, decoded into blocks; time-to-sample search, steps across blocks, the track's
// front carried between blocks loaded out of order, the state at a time, and the timeline's marks.
import { McapWriter, TempBuffer } from "@mcap/core";
import { afterEach, describe, expect, it, vi } from "vitest";
import type { Event, TrainerEvent } from "../src/net/protocol";
import { openRecording } from "../src/playback/loader";
import { chunkMessages, directionOf, F_IN_TISSUE, Recording, upperBound } from "../src/playback/recording";
import { PlaybackState, pressureChecks, timelineMarks, trainerAt, wrapDeg } from "../src/playback/state";

const T0 = 5_000_000_000n; // the loop's clock at the set-up, ns
const enc = new TextEncoder();

/** A zstd frame of raw blocks: what a compressor writes for incompressible data. */
function zstdStored(data: Uint8Array): Uint8Array {
  const parts: number[] = [0x28, 0xb5, 0x2f, 0xfd, 0xa0, ...u32(data.length)];
  const MAX = 128 * 1024;
  for (let o = 0; o < data.length || o === 0; o += MAX) {
    const n = Math.min(MAX, data.length - o);
    const last = o + n >= data.length ? 1 : 0;
    const h = last | (0 << 1) | (n << 3);
    parts.push(h & 0xff, (h >> 8) & 0xff, (h >> 16) & 0xff, ...data.subarray(o, o + n));
    if (n === 0) break;
  }
  return Uint8Array.from(parts);
}
function u32(v: number): number[] {
  return [v & 0xff, (v >> 8) & 0xff, (v >> 16) & 0xff, (v >>> 24) & 0xff];
}

/** A layer by depth (a made-up stack). */
function layerAt(d: number): string {
  if (d <= 0) return "skin";
  if (d < 8) return "fat";
  if (d < 20) return "interspinous_ligament";
  if (d < 22) return "ligamentum_flavum";
  return "epidural_space";
}

interface Fixture {
  bytes: Uint8Array;
  samples: number;
}

/** 3 s at 1 kHz: out of the skin for 0.5 s, then in at 10 mm/s, the plunger held from 2 s on. */
async function writeFixture(compressed: boolean): Promise<Fixture> {
  const buf = new TempBuffer();
  const w = new McapWriter({
    writable: buf,
    chunkSize: 32 * 1024,
    compressChunk: compressed ? (d) => ({ compression: "zstd", compressedData: zstdStored(d) }) : undefined,
  });
  await w.start({ profile: "", library: "test" });
  const schema = await w.registerSchema({ name: "s", encoding: "jsonschema", data: enc.encode("{}") });
  const ch = async (topic: string) => w.registerChannel({ schemaId: schema, topic, messageEncoding: "json", metadata: new Map() });
  const setup = await ch("/tuohy/setup");
  const sample = await ch("/tuohy/sample");
  const event = await ch("/tuohy/event");
  const trainer = await ch("/tuohy/trainer");
  const command = await ch("/tuohy/command");
  let seq = 0;
  const put = (channelId: number, t: bigint, v: unknown) => w.addMessage({ channelId, sequence: seq++, logTime: t, publishTime: t, data: enc.encode(JSON.stringify(v)) });
  await put(setup, T0, { session: { id: 3, trainee: "t", mode: "needle_insertion", patient: { layers: [{ name: "skin", top_mm: 0, thickness_mm: 2 }] } } });
  const n = 3000;
  // A rotation of 12 degrees about x: the needle tilted cephalad.
  const a = (12 * Math.PI) / 180;
  const q = [Math.sin(a / 2), 0, 0, Math.cos(a / 2)];
  for (let i = 0; i < n; i++) {
    const t = T0 + BigInt(i) * 1_000_000n;
    const d = i < 500 ? -1 : (i - 500) * 0.01;
    const inTissue = d > 0;
    const pressed = i >= 2000;
    await put(sample, t, {
      tick: 100 + i,
      in_tissue: inTissue,
      tip_mm: [0, d * 0.2, -d],
      depth_mm: d,
      layer: inTissue ? layerAt(d) : null,
      stage: "pre",
      axial_n: inTissue ? 1 + d * 0.1 : 0,
      model_force_n: [0, 0, 1],
      pressure_kpa: pressed ? (d < 20 ? 40 : 8) : null,
      buttons: 0,
      syringe_fitted: true,
      plunger_pressed: pressed,
      tool: "tuohy",
      safety_gain: 1,
      input: { position_mm: [0, 0, 0], rotation_xyzw: q, velocity_mm_s: [0, 0, 0] },
    });
    if (i === 1000) {
      await put(command, t, { time: { sec: 6, nsec: 0 }, client: 1, command: { type: "rotate_bevel", deg: 90 } });
      await put(command, t, { time: { sec: 6, nsec: 0 }, client: 1, command: { type: "rotate_bevel", deg: 45 }, refused: "no session" });
      await put(command, t, { time: { sec: 6, nsec: 0 }, client: 1, command: { type: "mark" } });
    }
    if (i === 1100) await put(command, t, { time: { sec: 6, nsec: 100_000_000 }, client: 1, command: { type: "rotate_bevel", deg: 180 } });
    if (i === 800) await put(event, t, { kind: "puncture", time: { sec: 5, nsec: 800_000_000 }, depth_mm: 3, layer: "skin", detail: "" });
    if (i === 2700) {
      await put(event, t, { kind: "loss_of_resistance", time: { sec: 7, nsec: 700_000_000 }, depth_mm: 22, layer: "epidural_space", detail: "" });
      await put(trainer, t, { type: "challenge_completed", t_ns: Number(t), id: "achieve_epidural_space", name: "Reach the epidural space", points: 100 });
    }
  }
  await w.end();
  return { bytes: buf.get().slice(), samples: n };
}

/** fetch as the server answers a recording: Range requests with 206 and Content-Range. */
function serve(bytes: Uint8Array, state = "finished") {
  const calls: string[] = [];
  const f = vi.fn(async (_url: string, init?: RequestInit) => {
    const range = new Headers(init?.headers).get("range");
    calls.push(range ?? "full");
    const headers = new Headers({ "x-tuohy-recording": state });
    if (!range) return new Response(bytes.slice(), { status: 200, headers });
    // A suffix range (the probe's tail) beyond the file is refused, as tower-http does.
    const suffix = /bytes=-(\d+)/.exec(range);
    if (suffix && Number(suffix[1]) > bytes.length) return new Response(null, { status: 416, headers });
    const [, a, b] = suffix ? [0, String(bytes.length - Number(suffix[1])), String(bytes.length - 1)] : /bytes=(\d+)-(\d+)/.exec(range)!;
    const lo = Number(a);
    const hi = Math.min(bytes.length - 1, Number(b));
    headers.set("content-range", `bytes ${lo}-${hi}/${bytes.length}`);
    return new Response(bytes.slice(lo, hi + 1), { status: 206, headers });
  });
  vi.stubGlobal("fetch", f);
  return calls;
}

afterEach(() => vi.unstubAllGlobals());

describe("a recording in the player", () => {
  for (const compressed of [false, true]) {
    it(`loads a finished file by ranges, first chunk first (${compressed ? "zstd" : "stored"} chunks)`, async () => {
      const fx = await writeFixture(compressed);
      const calls = serve(fx.bytes);
      const progress: number[] = [];
      const loaded = await openRecording("/api/sessions/3/recording", () => progress.push(1));
      const rec = loaded.recording;
      expect(loaded.indexed).toBe(true);
      // The probe's head and tail held the summary and the first chunk: two requests before it.
      expect(calls[0]).toBe("bytes=0-262143");
      expect(calls[1]).toBe(`bytes=${fx.bytes.length - 262144}-${fx.bytes.length - 1}`);
      expect(rec.blocks.length).toBeGreaterThan(3);
      // Before the background load: the first chunk only, and the set-up from it.
      expect(rec.blocks[0]).not.toBeNull();
      expect(rec.setup?.session.id).toBe(3);
      await loaded.done;
      expect(calls.every((c) => c !== "full")).toBe(true);
      expect(rec.prefix).toBe(rec.blocks.length);
      const total = rec.blocks.reduce((n, b) => n + (b?.n ?? 0), 0);
      expect(total).toBe(fx.samples);
      expect(rec.duration_s).toBeCloseTo(2.999, 6);
      expect(rec.events.map((e) => e.kind)).toEqual(["puncture", "loss_of_resistance"]);
      expect(rec.trainer).toHaveLength(1);

      // Time to sample: the last sample at or before the time, across blocks.
      for (const t of [0, 0.0005, 0.7, 1.2345, 2.5, 2.999, 10]) {
        const r = rec.sampleAt(t)!;
        expect(r).not.toBeNull();
        const ts = r.block.t_s[r.i]!;
        expect(ts).toBeLessThanOrEqual(Math.max(t, 0));
        expect(Math.min(t, 2.999) - ts).toBeLessThan(0.001 + 1e-9);
      }
      const r = rec.sampleAt(1.5)!;
      const s = rec.liveSample(r);
      expect(s.tick).toBe(1600);
      expect(s.depth_mm).toBeCloseTo(10, 4);
      expect(s.front_mm).toBeCloseTo(10, 4);
      expect(s.layer).toBe("interspinous_ligament");
      expect(s.in_tissue).toBe(true);
      expect(s.pressure_kpa).toBeNull();
      expect(s.vertical_deg).toBeCloseTo(12, 4);
      expect(s.horizontal_deg).toBeCloseTo(0, 6);
      // Steps across a block's edge, both ways.
      const first = rec.blocks[1]!;
      const back = rec.step({ block: first, i: 0 }, -1)!;
      expect(back.block).toBe(rec.blocks[0]);
      expect(back.i).toBe(rec.blocks[0]!.n - 1);
      expect(rec.step(back, 1)).toEqual({ block: first, i: 0 });
      expect(rec.step({ block: first, i: 0 }, 2 * fx.samples)).toBeNull();
    });
  }

  it("loads a chunk out of order for a seek, and fixes its track's front when the chunks before arrive", async () => {
    const fx = await writeFixture(false);
    serve(fx.bytes);
    const loaded = await openRecording("/x");
    const rec = loaded.recording;
    // A fresh recording from the same file, filled by hand: the last chunk first.
    const { McapIndexedReader } = await import("@mcap/core");
    const { RangeReadable } = await import("../src/playback/loader");
    const reader = await McapIndexedReader.Initialize({ readable: new RangeReadable("/x") });
    const topics = new Map([...reader.channelsById].map(([id, c]) => [id, c.topic]));
    const chunks = [...reader.chunkIndexes].sort((a, b) => Number(a.chunkStartOffset - b.chunkStartOffset));
    const r2 = new Recording(reader.statistics!.messageStartTime, chunks.map((c) => ({ start_ns: c.messageStartTime, end_ns: c.messageEndTime })), rec.duration_s);
    const raw = (k: number) => fx.bytes.subarray(Number(chunks[k]!.chunkStartOffset), Number(chunks[k]!.chunkStartOffset + chunks[k]!.chunkLength));
    const last = chunks.length - 1;
    r2.addChunk(last, chunkMessages(raw(last), topics));
    expect(r2.sampleAt(2.999)).not.toBeNull();
    expect(r2.sampleAt(0.1)).toBeNull();
    expect(r2.prefix).toBe(0);
    const lastBlock = r2.blocks[last]!;
    // Alone, its front starts at its own first depth...
    expect(lastBlock.front_mm[0]).toBeCloseTo(lastBlock.depth_mm[0]!, 5);
    for (let k = 0; k < last; k++) r2.addChunk(k, chunkMessages(raw(k), topics));
    expect(r2.prefix).toBe(chunks.length);
    // ... and with what came before, the track's deepest point so far (depth only grows here).
    const ref = r2.sampleAt(2.999)!;
    expect(ref.block.front_mm[ref.i]).toBeCloseTo(24.99, 3);
  });

  it("reads an in-progress file as a stream", async () => {
    const fx = await writeFixture(true);
    // A torn file: the summary and footer never written.
    const torn = fx.bytes.subarray(0, Math.floor(fx.bytes.length * 0.6));
    const calls = serve(torn, "in-progress");
    const loaded = await openRecording("/y");
    expect(loaded.indexed).toBe(false);
    expect(calls).toContain("full");
    const rec = loaded.recording;
    expect(rec.prefix).toBe(rec.blocks.length);
    const n = rec.blocks.reduce((a, b) => a + (b?.n ?? 0), 0);
    expect(n).toBeGreaterThan(500);
    expect(n).toBeLessThan(fx.samples);
  });

  it("shows the state at a time: the track, its layers in order, the gauge's loss of resistance", async () => {
    const fx = await writeFixture(false);
    serve(fx.bytes);
    const loaded = await openRecording("/z");
    await loaded.done;
    const st = new PlaybackState(loaded.recording, null, 1.5);
    st.build();
    st.show(loaded.recording.sampleAt(2.9)!);
    expect(st.entered).toEqual(["fat", "interspinous_ligament", "ligamentum_flavum", "epidural_space"]);
    expect(st.pose).not.toBeNull();
    expect(st.pose!.entry[2]).toBeCloseTo(0, 1);
    const g = st.gauge()!;
    expect(g.peak).toBe(40);
    expect(g.kpa).toBe(8);
    expect(g.lor).toBe(true);
    expect(st.forceDepth.length).toBeGreaterThan(100);
    expect(st.forceDepth.length).toBeLessThanOrEqual(3001);
    expect(st.trainer.state?.points).toBe(100);
    expect(st.trainer.state?.score).toBe(150);
    // The bevel's accepted turns (90 then 180: -90 wrapped), the refused one not; no mark (the
    // Tuohy was in hand, not the fingers).
    expect(st.trainer.state?.bevel_deg).toBe(-90);
    expect(st.trainer.state?.mark_mm).toBeNull();
    expect(st.trainerDraw()).toEqual({ mark_mm: null, catheter: null, needleRemoved: false, blood: false });
    // The pressure trace: the plunger's hold from 2 s, and the whole path in tissue.
    expect(st.pressureTime.length).toBeGreaterThan(200);
    expect(st.pathCount).toBeGreaterThan(50);
    expect(st.pathShown(0.4)).toBe(0);
    expect(st.pathShown(10)).toBe(st.pathCount);
    // Out of the skin: no track, nothing entered.
    st.show(loaded.recording.sampleAt(0.2)!);
    expect(st.pose).toBeNull();
    expect(st.entered).toEqual([]);
    expect(st.sample!.in_tissue).toBe(false);
    expect(loaded.recording.blocks[0]!.flags[0]! & F_IN_TISSUE).toBe(0);
    expect(pressureChecks(loaded.recording)).toEqual([2]);
    // A mark's seek: the first sample in the event's layer, a few ticks on.
    expect(loaded.recording.firstInLayer(2.65, 0.1, "epidural_space")).toBeCloseTo(2.7, 9);
    expect(loaded.recording.firstInLayer(2.5, 0.1, "epidural_space")).toBeNull();
    expect(loaded.recording.firstInLayer(2.5, 0.1, "no_such_layer")).toBeNull();
  });
});

describe("the timeline's marks", () => {
  const ev = (kind: Event["kind"], sec: number, layer: string | null = null): Event => ({ kind, time: { sec, nsec: 0 }, depth_mm: 12.34, layer, detail: "" });
  it("marks punctures, losses of resistance, bone, the dura, challenges and checks, once each, in time order", () => {
    const events = [ev("contact", 1), ev("puncture", 2, "skin"), ev("entered_layer", 2, "fat"), ev("loss_of_resistance", 9, "epidural_space"), ev("bone_contact", 4), ev("dural_puncture", 11)];
    const trainer: TrainerEvent[] = [
      { type: "challenge_completed", t_ns: 9.5e9, id: "a", name: "Epidural space", points: 100 },
      { type: "challenge_failed", t_ns: 3e9, id: "b", name: "Angle", reason: "too steep" },
      { type: "step_changed", t_ns: 0, step: "epidural_insertion" },
      { type: "warning", t_ns: 11e9, warning: "dural_puncture", text: "Dural puncture" },
    ];
    // The API's copy of each event and the recording's: one mark.
    const marks = timelineMarks([...events, ...events], trainer, [5, 8], (e) => e.time.sec, (ns) => ns / 1e9);
    expect(marks.map((m) => [m.t_s, m.kind, m.tone])).toEqual([
      [2, "puncture", "info"],
      [3, "challenge_failed", "bad"],
      [4, "bone_contact", "warn"],
      [5, "pressure_check", "info"],
      [8, "pressure_check", "info"],
      [9, "loss_of_resistance", "ok"],
      [9.5, "challenge_completed", "ok"],
      [11, "dural_puncture", "bad"],
      [11, "warning:dural_puncture", "bad"],
    ]);
    expect(marks.find((m) => m.kind === "loss_of_resistance")!.label).toBe("Loss of resistance — epidural space (12.3 mm)");
  });

  it("sums the trainer's points up to a time; a dural puncture scores 0", () => {
    const tr: TrainerEvent[] = [
      { type: "challenge_completed", t_ns: 1e9, id: "a", name: "A", points: 30 },
      { type: "challenge_completed", t_ns: 2e9, id: "b", name: "B", points: 70 },
      { type: "warning", t_ns: 3e9, warning: "dural_puncture", text: "x" },
    ];
    const at = (t: number) => trainerAt(tr, (ns) => ns / 1e9, t, 2, null);
    expect(at(0.5).state).toBeNull();
    expect(at(1.5).state!.score).toBe(60);
    expect(at(2.5).state!.score).toBe(200);
    expect(at(3.5).state!.score).toBe(0);
  });
});

describe("searches", () => {
  it("wraps angles as the trainer does", () => {
    expect([0, 90, 180, 270, -190, 540].map(wrapDeg)).toEqual([0, 90, -180, -90, 170, -180]);
  });
  it("upperBound finds the first greater value", () => {
    const a = Float64Array.from([0, 1, 1, 2, 5]);
    expect([-1, 0, 0.5, 1, 2, 4, 5, 6].map((v) => upperBound(a, a.length, v))).toEqual([0, 1, 1, 3, 4, 4, 5, 5]);
    expect(upperBound(a, 0, 3)).toBe(0);
  });
  it("the direction of the identity rotation is -z, and of a quarter turn about x is +y", () => {
    expect(directionOf([0, 0, 0, 1]).map((v) => v + 0)).toEqual([0, 0, -1]);
    const s = Math.SQRT1_2;
    const d = directionOf([s, 0, 0, s]);
    expect(d[0]).toBeCloseTo(0, 9);
    expect(d[1]).toBeCloseTo(1, 9);
    expect(d[2]).toBeCloseTo(0, 9);
  });
});
