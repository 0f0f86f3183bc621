//! A session's recording as the player holds it: the `/tuohy/sample` messages of each MCAP chunk
//! decoded into compact typed arrays (one `SampleBlock` per chunk), the events and the trainer's
//! decisions, and the searches over them (time to sample, sample to live sample). Pure data: no
//! DOM, no fetch, no three.js; the loader (`loader.ts`) feeds it bytes.

import { decompress as zstdDecompress } from "fzstd";
import { anglesOf } from "../anatomy";
import type { Anatomy, Event, LiveSample, SessionView, StageMsg, SyringeState, Time, TissuePath, Tool, TrainerEvent } from "../net/protocol";

/** What a recording starts with, as far as the player reads it: the session and, in a recording
 * made since the spine was recorded, the anatomy the session felt (its bone pieces). */
export interface RecordingSetup {
  session: SessionView;
  anatomy?: Anatomy | null;
}

export const SAMPLE_TOPIC = "/tuohy/sample";
export const EVENT_TOPIC = "/tuohy/event";
export const TRAINER_TOPIC = "/tuohy/trainer";
export const SETUP_TOPIC = "/tuohy/setup";
export const COMMAND_TOPIC = "/tuohy/command";
/** The tissues along the needle's path (absent from recordings made before it was recorded). */
export const TISSUE_PATH_TOPIC = "/tuohy/tissue_path";

/** A recorded `tissue_path`, at its time (s from the recording's start). */
export interface TimedTissuePath {
  t_s: number;
  path: TissuePath;
}

/** The tools, by the code a block stores (protocol order). */
export const TOOL_CODES: readonly Tool[] = ["tuohy", "anaesthetic_syringe", "swab", "palpation", "catheter"];

/** `SampleBlock.syringe`'s numbers per sample. */
const SYRINGE_FIELDS = 5;

/** Flag bits of `SampleBlock.flags`. */
export const F_IN_TISSUE = 1;
export const F_SYRINGE = 2;
export const F_PLUNGER = 4;
export const F_POST = 8;
/** The fitted syringe holds air. */
export const F_AIR = 16;

/** One message as read from a chunk or a stream. */
export interface RawMessage {
  topic: string;
  logTimeNs: bigint;
  data: Uint8Array;
}

/** The `/tuohy/sample` fields the player reads (recording.rs `RecordedSample`). */
interface RecordedSample {
  tick: number;
  in_tissue: boolean;
  tip_mm: [number, number, number];
  depth_mm: number;
  layer: string | null;
  stage: StageMsg;
  axial_n: number;
  model_force_n: [number, number, number];
  pressure_kpa: number | null;
  buttons: number;
  syringe_fitted: boolean;
  plunger_pressed: boolean;
  syringe?: SyringeState;
  tool: Tool;
  safety_gain: number;
  input: { rotation_xyzw: [number, number, number, number] };
}

/** The samples of one chunk, column by column. Times are seconds from the recording's start. */
export class SampleBlock {
  readonly t_s: Float64Array;
  readonly tick: Uint32Array;
  readonly depth_mm: Float32Array;
  /** The deepest depth on the track so far (recomputed with the block before: `carryFront`). */
  readonly front_mm: Float32Array;
  readonly axial_n: Float32Array;
  /** The gauge, kPa (the syringe barrel's, where recorded); NaN while the plunger is up. */
  readonly pressure_kpa: Float32Array;
  /**
   * The syringe per sample: the barrel's pressure (kPa), the plunger's travel (mm), the space in
   * front of it (mL), its force (N) and what has been injected (mL); NaN pressure: none recorded.
   */
  readonly syringe: Float32Array;
  /** x, y, z per sample. */
  readonly tip_mm: Float32Array;
  readonly dir: Float32Array;
  readonly model_force_n: Float32Array;
  readonly safety_gain: Float32Array;
  /** Index into `layerNames` (0: none). */
  readonly layer: Uint8Array;
  /** The block's own layer names (a block is decoded alone, in a worker maybe). */
  readonly layerNames: string[] = [""];
  readonly flags: Uint8Array;
  readonly tool: Uint8Array;
  readonly buttons: Uint8Array;
  n = 0;

  constructor(capacity: number) {
    this.t_s = new Float64Array(capacity);
    this.tick = new Uint32Array(capacity);
    this.depth_mm = new Float32Array(capacity);
    this.front_mm = new Float32Array(capacity);
    this.axial_n = new Float32Array(capacity);
    this.pressure_kpa = new Float32Array(capacity);
    this.syringe = new Float32Array(capacity * SYRINGE_FIELDS);
    this.tip_mm = new Float32Array(capacity * 3);
    this.dir = new Float32Array(capacity * 3);
    this.model_force_n = new Float32Array(capacity * 3);
    this.safety_gain = new Float32Array(capacity);
    this.layer = new Uint8Array(capacity);
    this.flags = new Uint8Array(capacity);
    this.tool = new Uint8Array(capacity);
    this.buttons = new Uint8Array(capacity);
  }

  /** A block that came from a worker (its fields, cloned or transferred). */
  static revive(data: SampleBlock): SampleBlock {
    return Object.assign(Object.create(SampleBlock.prototype) as SampleBlock, data);
  }

  /** The typed arrays' buffers, for a transfer to another thread. */
  buffers(): ArrayBuffer[] {
    return [this.t_s, this.tick, this.depth_mm, this.front_mm, this.axial_n, this.pressure_kpa, this.syringe, this.tip_mm, this.dir, this.model_force_n, this.safety_gain, this.layer, this.flags, this.tool, this.buttons].map((a) => a.buffer as ArrayBuffer);
  }

  layerCode(name: string | null): number {
    if (!name) return 0;
    let i = this.layerNames.indexOf(name);
    if (i < 0) {
      i = this.layerNames.length;
      this.layerNames.push(name);
    }
    return i;
  }

  get start_s(): number {
    return this.n ? this.t_s[0]! : Number.NaN;
  }
  get end_s(): number {
    return this.n ? this.t_s[this.n - 1]! : Number.NaN;
  }

  /** The deepest point of the track carried in from the block before (its last front, in tissue). */
  carryFront(before: number): void {
    let front = before;
    for (let i = 0; i < this.n; i++) {
      if (!(this.flags[i]! & F_IN_TISSUE)) front = 0;
      else front = Math.max(front, this.depth_mm[i]!);
      this.front_mm[i] = front;
    }
  }

  /** The last sample at or before `t_s` (0 when `t_s` is before the first). */
  indexAt(t_s: number): number {
    return Math.max(0, upperBound(this.t_s, this.n, t_s) - 1);
  }
}

/** The first index in the sorted `a[0..n)` whose value is greater than `v`. */
export function upperBound(a: ArrayLike<number>, n: number, v: number): number {
  let lo = 0;
  let hi = n;
  while (lo < hi) {
    const mid = (lo + hi) >>> 1;
    if (a[mid]! <= v) lo = mid + 1;
    else hi = mid;
  }
  return lo;
}

/** The needle's direction (hub to tip): the stylus's -Z through the rotation `[x, y, z, w]`. */
export function directionOf(q: readonly number[]): [number, number, number] {
  const [x, y, z, w] = q as [number, number, number, number];
  const n = Math.hypot(x, y, z, w) || 1;
  const [a, b, c, d] = [x / n, y / n, z / n, w / n];
  return [-2 * (a * c + d * b), -2 * (b * c - d * a), -(1 - 2 * (a * a + b * b))];
}

/** Where one sample lives: its block and its index in it. */
export interface SampleRef {
  block: SampleBlock;
  i: number;
}

/** A timeline mark: an event, a trainer decision, or a challenge. */
export interface Mark {
  t_s: number;
  kind: string;
  label: string;
  tone: "ok" | "bad" | "warn" | "info";
  /** The layer an event names (its samples show it a few ticks after the event's time). */
  layer?: string | null;
}

const decoder = new TextDecoder();

/**
 * A recording being filled: its blocks by chunk (slot k is chunk k, null until loaded), its events
 * and trainer decisions, the layer names its blocks index, and its start on the loop's clock.
 */
export class Recording {
  /** The recording's start, ns on the loop's clock (its first message). */
  readonly t0_ns: bigint;
  /** Each chunk's first and last message time, s from the start (from the chunk index). */
  readonly chunkStart_s: Float64Array;
  readonly chunkEnd_s: Float64Array;
  readonly blocks: Array<SampleBlock | null>;
  events: Event[] = [];
  trainer: TrainerEvent[] = [];
  commands: RecordedCommand[] = [];
  /** The tissues along the needle's path, each time the gateway cast it, oldest first. */
  tissuePaths: TimedTissuePath[] = [];
  setup: RecordingSetup | null = null;
  /** Bumped whenever a block, an event or the set-up arrives. */
  version = 0;
  /** How many blocks from the first are loaded without a gap. */
  prefix = 0;

  constructor(
    t0_ns: bigint,
    chunks: ReadonlyArray<{ start_ns: bigint; end_ns: bigint }>,
    /** The recording's length, s (the last message's time). */
    public duration_s: number,
  ) {
    this.t0_ns = t0_ns;
    this.chunkStart_s = Float64Array.from(chunks, (c) => this.seconds(c.start_ns));
    this.chunkEnd_s = Float64Array.from(chunks, (c) => this.seconds(c.end_ns));
    this.blocks = chunks.map(() => null);
  }

  seconds(ns: bigint): number {
    return Number(ns - this.t0_ns) / 1e9;
  }

  timeS(t: Time): number {
    return this.seconds(BigInt(t.sec) * 1_000_000_000n + BigInt(t.nsec));
  }

  /** The chunk whose span holds `t_s` (or the last that starts before it). */
  chunkAt(t_s: number): number {
    return Math.max(0, Math.min(this.blocks.length - 1, upperBound(this.chunkStart_s, this.chunkStart_s.length, t_s) - 1));
  }

  /** Decodes one chunk's messages into its block (and its events) and links it to its neighbours. */
  addChunk(k: number, messages: readonly RawMessage[]): SampleBlock {
    return this.addDecoded(k, decodeMessages(messages, this.t0_ns));
  }

  /** A chunk decoded here or in a worker: its block in slot k, its other messages kept. */
  addDecoded(k: number, d: DecodedChunk): SampleBlock {
    const b = d.block;
    this.events.push(...d.events);
    this.trainer.push(...d.trainer);
    if (d.commands.length) {
      this.commands.push(...d.commands);
      this.commands.sort((a, b) => a.t_s - b.t_s);
    }
    if (d.tissuePaths?.length) {
      this.tissuePaths.push(...d.tissuePaths);
      this.tissuePaths.sort((a, b) => a.t_s - b.t_s);
    }
    if (d.setup) this.setup = d.setup;
    this.blocks[k] = b;
    const before = k > 0 ? this.blocks[k - 1] : null;
    b.carryFront(before && before.n ? before.front_mm[before.n - 1]! : 0);
    // A block loaded earlier (a seek's) after this one: its track's front now has what came before.
    for (let j = k + 1; j < this.blocks.length; j++) {
      const next = this.blocks[j];
      const prev = this.blocks[j - 1]!;
      if (!next) break;
      next.carryFront(prev.n ? prev.front_mm[prev.n - 1]! : 0);
    }
    while (this.prefix < this.blocks.length && this.blocks[this.prefix]) this.prefix++;
    this.version++;
    return b;
  }

  /** The last tissue path cast at or before `t_s` (of the chunks loaded), or null. */
  tissuePathAt(t_s: number): TissuePath | null {
    let lo = 0;
    let hi = this.tissuePaths.length;
    while (lo < hi) {
      const mid = (lo + hi) >>> 1;
      if (this.tissuePaths[mid]!.t_s <= t_s) lo = mid + 1;
      else hi = mid;
    }
    return lo ? this.tissuePaths[lo - 1]!.path : null;
  }

  /** The last loaded sample at or before `t_s` in its chunk, or null when that chunk is not loaded. */
  sampleAt(t_s: number): SampleRef | null {
    let k = this.chunkAt(t_s);
    // Before a chunk's first sample (its set-up message, say): the chunk before's last sample.
    for (; k >= 0; k--) {
      const b = this.blocks[k];
      if (!b) return null;
      if (b.n && b.t_s[0]! <= t_s) return { block: b, i: b.indexAt(t_s) };
      if (k === 0 && b.n) return { block: b, i: 0 };
    }
    return null;
  }

  /**
   * The time of the first loaded sample in [t_s, t_s + within_s] whose tip is in `layer`, or null.
   * (An event's time comes a few ticks before the first sample that shows it: a mark seeks there.)
   */
  firstInLayer(t_s: number, within_s: number, layer: string): number | null {
    for (let r = this.sampleAt(t_s); r; r = this.step(r, 1)) {
      const t = r.block.t_s[r.i]!;
      if (t > t_s + within_s) return null;
      if (t >= t_s && r.block.layerNames[r.block.layer[r.i]!] === layer) return t;
    }
    return null;
  }

  /** The sample `step` samples after (or before) `r`, across blocks; null past a gap or an end. */
  step(r: SampleRef, step: number): SampleRef | null {
    let k = this.blocks.indexOf(r.block);
    let i = r.i + step;
    while (i < 0 || i >= (this.blocks[k]?.n ?? 0)) {
      if (i < 0) {
        k--;
        const b = this.blocks[k];
        if (!b) return null;
        i += b.n;
      } else {
        i -= this.blocks[k]!.n;
        k++;
        if (!this.blocks[k]) return null;
      }
    }
    return { block: this.blocks[k]!, i };
  }

  /** The sample as the HUD and the scene see a live one (what was not recorded is derived). */
  liveSample(r: SampleRef, timeOf: (t_s: number) => Time = () => ({ sec: 0, nsec: 0 })): LiveSample {
    const { block: b, i } = r;
    const v3 = (a: Float32Array): [number, number, number] => [a[i * 3]!, a[i * 3 + 1]!, a[i * 3 + 2]!];
    const dir = v3(b.dir);
    const ang = anglesOf(dir);
    const f = b.flags[i]!;
    const mf = v3(b.model_force_n);
    const g = b.safety_gain[i]!;
    const p = b.pressure_kpa[i]!;
    const axial = b.axial_n[i]!;
    const y = b.syringe.subarray(i * SYRINGE_FIELDS, (i + 1) * SYRINGE_FIELDS);
    return {
      tick: b.tick[i]!,
      time: timeOf(b.t_s[i]!),
      in_tissue: (f & F_IN_TISSUE) !== 0,
      tip_mm: v3(b.tip_mm),
      direction: dir,
      depth_mm: b.depth_mm[i]!,
      front_mm: b.front_mm[i]!,
      layer: b.layerNames[b.layer[i]!] || null,
      stage: f & F_POST ? "post" : "pre",
      force: { axial_n: axial, stiffness_n: 0, cutting_friction_n: 0, shaft_friction_n: 0, damping_n: 0, bending_n: 0 },
      model_force_n: mf,
      rendered_force_n: [mf[0] * g, mf[1] * g, mf[2] * g],
      vertical_deg: ang.vertical_deg,
      horizontal_deg: ang.horizontal_deg,
      pressure_kpa: Number.isNaN(p) ? null : p,
      buttons: b.buttons[i]!,
      syringe_fitted: (f & F_SYRINGE) !== 0,
      plunger_pressed: (f & F_PLUNGER) !== 0,
      ...(Number.isNaN(y[0]!) ? {} : { syringe: { contents: f & F_AIR ? "air" : "saline", pressure_kpa: y[0]!, plunger_mm: y[1]!, barrel_ml: y[2]!, force_n: y[3]!, injected_ml: y[4]! } }),
      tool: TOOL_CODES[b.tool[i]!] ?? "tuohy",
      safety_gain: g,
    };
  }
}

// ---- Decoding -------------------------------------------------------------------------------

/** A command the player shows the effect of (recording.rs `CommandRecord`). */
export interface RecordedCommand {
  t_s: number;
  type: "rotate_bevel" | "mark";
  deg: number;
}

/** One chunk decoded: its samples as a block, its other messages as objects. */
export interface DecodedChunk {
  block: SampleBlock;
  events: Event[];
  trainer: TrainerEvent[];
  /** The commands the trainer took (refused ones left out): the bevel's turns and the marks. */
  commands: RecordedCommand[];
  /** The tissue paths cast in the chunk (absent: none). */
  tissuePaths?: TimedTissuePath[];
  setup: RecordingSetup | null;
}

/** Decodes a chunk's messages (times from `t0_ns`, the recording's start). */
export function decodeMessages(messages: readonly RawMessage[], t0_ns: bigint): DecodedChunk {
  let count = 0;
  for (const m of messages) if (m.topic === SAMPLE_TOPIC) count++;
  const d: DecodedChunk = { block: new SampleBlock(count), events: [], trainer: [], commands: [], tissuePaths: [], setup: null };
  for (const m of messages) {
    if (m.topic === SAMPLE_TOPIC) pushSample(d.block, m, t0_ns);
    else if (m.topic === EVENT_TOPIC) d.events.push(JSON.parse(decoder.decode(m.data)) as Event);
    else if (m.topic === TRAINER_TOPIC) d.trainer.push(JSON.parse(decoder.decode(m.data)) as TrainerEvent);
    else if (m.topic === COMMAND_TOPIC) {
      const c = JSON.parse(decoder.decode(m.data)) as { time: Time; command: { type: string; deg?: number }; refused?: string };
      if (!c.refused && (c.command.type === "rotate_bevel" || c.command.type === "mark")) d.commands.push({ t_s: Number(m.logTimeNs - t0_ns) / 1e9, type: c.command.type, deg: c.command.deg ?? 0 });
    } else if (m.topic === TISSUE_PATH_TOPIC) d.tissuePaths!.push({ t_s: Number(m.logTimeNs - t0_ns) / 1e9, path: JSON.parse(decoder.decode(m.data)) as TissuePath });
    else if (m.topic === SETUP_TOPIC) d.setup = JSON.parse(decoder.decode(m.data)) as { session: SessionView };
  }
  return d;
}

function pushSample(b: SampleBlock, m: RawMessage, t0_ns: bigint): void {
  const s = JSON.parse(decoder.decode(m.data)) as RecordedSample;
  const i = b.n++;
  b.t_s[i] = Number(m.logTimeNs - t0_ns) / 1e9;
  b.tick[i] = s.tick;
  b.depth_mm[i] = s.depth_mm;
  b.axial_n[i] = s.axial_n;
  const y = s.syringe;
  b.pressure_kpa[i] = (s.plunger_pressed && y ? y.pressure_kpa : s.pressure_kpa) ?? Number.NaN;
  b.syringe.set(y ? [y.pressure_kpa, y.plunger_mm, y.barrel_ml, y.force_n, y.injected_ml] : [Number.NaN, 0, 0, 0, 0], i * SYRINGE_FIELDS);
  b.tip_mm.set(s.tip_mm, i * 3);
  b.dir.set(directionOf(s.input.rotation_xyzw), i * 3);
  b.model_force_n.set(s.model_force_n, i * 3);
  b.safety_gain[i] = s.safety_gain;
  b.layer[i] = b.layerCode(s.layer);
  b.flags[i] = (s.in_tissue ? F_IN_TISSUE : 0) | (s.syringe_fitted ? F_SYRINGE : 0) | (s.plunger_pressed ? F_PLUNGER : 0) | (s.stage === "post" ? F_POST : 0) | (y?.contents === "air" ? F_AIR : 0);
  b.tool[i] = Math.max(0, TOOL_CODES.indexOf(s.tool));
  b.buttons[i] = s.buttons;
}

// ---- MCAP chunks ----------------------------------------------------------------------------

const OP_SCHEMA = 0x03;
const OP_CHANNEL = 0x04;
const OP_MESSAGE = 0x05;
const OP_CHUNK = 0x06;

/** Decompresses a chunk's records (zstd, or none: no other codec is bundled). */
export function decompressChunk(compression: string, data: Uint8Array, size: number): Uint8Array {
  if (compression === "") return data;
  if (compression === "zstd") return zstdDecompress(data, new Uint8Array(size));
  throw new Error(`the recording's chunks are compressed with ${compression}; only zstd is supported`);
}

/**
 * The messages of one Chunk record (its bytes from its opcode on). `topics` names the channels (the
 * summary's); a Channel record inside the chunk adds to it.
 */
export function chunkMessages(record: Uint8Array, topics: Map<number, string>): RawMessage[] {
  const v = new DataView(record.buffer, record.byteOffset, record.byteLength);
  if (v.getUint8(0) !== OP_CHUNK) throw new Error(`expected a chunk record, found opcode ${v.getUint8(0)}`);
  let o = 9;
  o += 16; // message start and end times
  const size = Number(v.getBigUint64(o, true));
  o += 8 + 4; // uncompressed size, crc
  const clen = v.getUint32(o, true);
  o += 4;
  const compression = decoder.decode(record.subarray(o, o + clen));
  o += clen;
  const rlen = Number(v.getBigUint64(o, true));
  o += 8;
  const records = decompressChunk(compression, record.subarray(o, o + rlen), size);
  return recordsMessages(records, topics);
}

/** The messages among a run of records (a chunk's decompressed content). */
export function recordsMessages(records: Uint8Array, topics: Map<number, string>): RawMessage[] {
  const v = new DataView(records.buffer, records.byteOffset, records.byteLength);
  const out: RawMessage[] = [];
  let o = 0;
  while (o + 9 <= records.byteLength) {
    const op = v.getUint8(o);
    const len = Number(v.getBigUint64(o + 1, true));
    const body = o + 9;
    if (op === OP_MESSAGE) {
      const channel = v.getUint16(body, true);
      out.push({ topic: topics.get(channel) ?? "", logTimeNs: v.getBigUint64(body + 6, true), data: records.subarray(body + 22, body + len) });
    } else if (op === OP_CHANNEL) {
      const id = v.getUint16(body, true);
      const tlen = v.getUint32(body + 4, true);
      topics.set(id, decoder.decode(records.subarray(body + 8, body + 8 + tlen)));
    } else if (op !== OP_SCHEMA) {
      // Other records in a chunk are not ours to read.
    }
    o = body + len;
  }
  return out;
}
