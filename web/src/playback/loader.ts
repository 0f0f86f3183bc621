//! Loads a recording over HTTP into a `Recording`: a finished file through its summary (MCAP's
//! indexed reader over Range requests), its first chunk first, then the rest in chunk order in the
//! background, a seek's chunk ahead of the queue; an in-progress or torn one with the streaming
//! reader over one full fetch. No DOM beyond fetch.

import { McapIndexedReader, McapStreamReader } from "@mcap/core";
import type { IReadable } from "@mcap/core";
import { apiFetch } from "../net/api";
import { chunkMessages, decompressChunk, Recording, SampleBlock, type RawMessage } from "./recording";
import type { WorkerIn, WorkerOut } from "./decode.worker";

/** An MCAP file read by byte ranges (`Range: bytes=a-b`, answered 206), its head and tail held. */
export class RangeReadable implements IReadable {
  private total: bigint | null = null;
  /** Bytes fetched, for the figures. */
  bytes = 0;
  requests = 0;
  /** Pieces of the file already here (the probe's head and tail): reads inside them cost nothing. */
  private readonly held: Array<{ offset: bigint; data: Uint8Array }> = [];

  constructor(
    readonly url: string,
    size: bigint | null = null,
    held: Array<{ offset: bigint; data: Uint8Array }> = [],
  ) {
    this.total = size;
    this.held = held;
  }

  async size(): Promise<bigint> {
    this.total ??= (await probeRecording(this.url)).size;
    return this.total;
  }

  async read(offset: bigint, size: bigint): Promise<Uint8Array> {
    if (size === 0n) return new Uint8Array(0);
    for (const h of this.held) {
      if (offset >= h.offset && offset + size <= h.offset + BigInt(h.data.byteLength)) {
        const o = Number(offset - h.offset);
        return h.data.subarray(o, o + Number(size));
      }
    }
    const end = offset + size - 1n;
    this.requests++;
    const r = await apiFetch(this.url, { headers: { range: `bytes=${offset}-${end}` } });
    if (r.status !== 206) throw new Error(`a range of the recording came back with status ${r.status}, not 206`);
    const b = new Uint8Array(await r.arrayBuffer());
    this.bytes += b.byteLength;
    if (BigInt(b.byteLength) !== size) throw new Error(`asked ${size} bytes of the recording at ${offset}, got ${b.byteLength}`);
    return b;
  }
}

/**
 * How much of the file's head and tail the probe fetches: the head holds the first chunk (about a
 * second of samples, 50 kB here) and the tail the summary (a 10-minute file's is about 100 kB), so
 * the first frame waits for two requests, not four in a row.
 */
export const PROBE_BYTES = 256 * 1024;

export interface Probe {
  size: bigint;
  finished: boolean;
  held: Array<{ offset: bigint; data: Uint8Array }>;
}

/** A recording's size and state (`Content-Range`, `x-tuohy-recording`), with its head and tail. */
export async function probeRecording(url: string, bytes = 1): Promise<Probe> {
  const r = await apiFetch(url, { headers: { range: `bytes=0-${bytes - 1}` } });
  const cr = r.headers.get("content-range");
  const m = cr ? /\/(\d+)$/.exec(cr) : null;
  if (r.status === 404) throw new Error("this session has no recording (404)");
  if (r.status !== 206 || !m) throw new Error(`the recording's server does not answer range requests (status ${r.status})`);
  const size = BigInt(m[1]!);
  // The tail, once the size is known (a suffix range at the same time would save a round trip, but
  // the server refuses one longer than the file with 416, which the browser logs as an error).
  const tailAt = size > BigInt(bytes) ? size - BigInt(bytes) : null;
  const tail = tailAt !== null && bytes > 1 ? apiFetch(url, { headers: { range: `bytes=${tailAt}-${size - 1n}` } }) : null;
  const held = [{ offset: 0n, data: new Uint8Array(await r.arrayBuffer()) }];
  const t = await tail;
  if (t?.status === 206 && tailAt !== null) held.push({ offset: tailAt, data: new Uint8Array(await t.arrayBuffer()) });
  else await t?.arrayBuffer().catch(() => null);
  return { size, finished: r.headers.get("x-tuohy-recording") !== "in-progress", held };
}

interface ChunkSpan {
  offset: bigint;
  length: bigint;
  start_ns: bigint;
  end_ns: bigint;
}

/** Chunks fetched together by the background load (one request per this many). */
const BATCH = 24;

export interface Loaded {
  recording: Recording;
  /** Whether the file was read through its index (finished) or streamed. */
  indexed: boolean;
  /** Resolves when every chunk is in. */
  done: Promise<void>;
  /** Loads the chunk that holds `t_s` now (resolves at once when it is in). */
  need(t_s: number): Promise<void>;
}

/**
 * Opens the recording at `url`: indexed when the server says it is finished, else streamed.
 * `onProgress` is called for each chunk that arrives later (a function, or an object whose
 * `progress` the caller may set once it is ready to draw).
 */
export async function openRecording(url: string, progress: (() => void) | { progress: () => void } = () => {}): Promise<Loaded> {
  const onProgress = typeof progress === "function" ? progress : () => progress.progress();
  // The decoding worker starts (its thread, its code) while the probe and the summary come: the
  // first chunk is its first job.
  const worker = typeof Worker === "undefined" ? null : new Worker(new URL("./decode.worker.ts", import.meta.url), { type: "module" });
  const probe = await probeRecording(url, PROBE_BYTES).catch((e: Error) => {
    worker?.terminate();
    throw e;
  });
  performance.mark("tuohy:probed");
  if (probe.finished) {
    try {
      return await openIndexed(url, probe, onProgress, worker);
    } catch (e) {
      // An interrupted session's file can be torn (no summary): read it as a stream.
      console.warn(`reading the recording as a stream: ${(e as Error).message}`);
    }
  }
  worker?.terminate();
  return openStreamed(url, onProgress);
}

/** A finished file, through its index; `worker` (a decode.worker.ts, or none: then the page) loads its chunks. */
async function openIndexed(url: string, probe: Probe, onProgress: () => void, worker: Worker | null): Promise<Loaded> {
  const readable = new RangeReadable(url, probe.size, probe.held);
  const reader = await McapIndexedReader.Initialize({ readable, decompressHandlers: { zstd: (b, n) => decompressChunk("zstd", b, Number(n)) } });
  const topics = new Map<number, string>();
  for (const [id, c] of reader.channelsById) topics.set(id, c.topic);
  const chunks: ChunkSpan[] = [...reader.chunkIndexes]
    .sort((a, b) => (a.chunkStartOffset < b.chunkStartOffset ? -1 : 1))
    .map((c) => ({ offset: c.chunkStartOffset, length: c.chunkLength, start_ns: c.messageStartTime, end_ns: c.messageEndTime }));
  if (!chunks.length) throw new Error("the recording has no chunks");
  performance.mark("tuohy:summary");
  const st = reader.statistics;
  const t0 = st ? st.messageStartTime : chunks[0]!.start_ns;
  const end = st ? st.messageEndTime : chunks[chunks.length - 1]!.end_ns;
  const rec = new Recording(t0, chunks, Number(end - t0) / 1e9);
  const inFlight = new Map<number, Promise<void>>();
  /** Tells the background loader a chunk is in (a seek's). */
  let haveChunk = (_k: number) => {};
  /** Holds the background loader while a seek's chunk loads (+1), and lets it go (-1). */
  let holdBackground = (_d: 1 | -1) => {};

  const add = (k: number, bytes: Uint8Array) => {
    if (rec.blocks[k]) return;
    rec.addChunk(k, chunkMessages(bytes, topics));
    haveChunk(k);
    onProgress();
  };
  const fetchOne = (k: number): Promise<void> => {
    if (rec.blocks[k]) return Promise.resolve();
    let p = inFlight.get(k);
    if (!p) {
      const c = chunks[k]!;
      holdBackground(1);
      p = readable.read(c.offset, c.length).then((b) => add(k, b));
      p.finally(() => {
        inFlight.delete(k);
        holdBackground(-1);
      }).catch(() => {});
      inFlight.set(k, p);
    }
    return p;
  };
  // The first frame needs the first chunk (the set-up and the first second of samples). With a
  // worker, the worker fetches and decodes it first, alone, then the rest: the page's thread is
  // loading and starting the player meanwhile (decoding it here, cold, was some 140 ms of that
  // thread's time before the first frame, scripts/bench-playback's trace).
  let done: Promise<void>;
  if (!worker) {
    await fetchOne(0);
    done = loadHere();
  } else {
    const w = loadInWorker(worker);
    done = w.done;
    await w.first;
  }
  /** The rest in the page itself (no workers: the unit tests' node), a chunk per task. */
  async function loadHere(): Promise<void> {
    for (let k = 1; k < chunks.length; k += BATCH) {
      const last = Math.min(chunks.length, k + BATCH) - 1;
      let from = k;
      while (from <= last && rec.blocks[from]) from++;
      if (from > last) continue;
      const a = chunks[from]!.offset;
      const z = chunks[last]!.offset + chunks[last]!.length;
      const bytes = await readable.read(a, z - a);
      for (let j = from; j <= last; j++) {
        const c = chunks[j]!;
        const o = Number(c.offset - a);
        add(j, bytes.subarray(o, o + Number(c.length)));
        // One chunk's decoding at a time: a seek or a frame gets the main thread in between.
        await yieldToMain();
      }
    }
  }
  /**
   * Everything in a worker, the first chunk first (`first`: it is in): the page's thread stays
   * free for frames and seeks.
   */
  function loadInWorker(w: Worker): { first: Promise<void>; done: Promise<void> } {
    haveChunk = (k) => w.postMessage({ type: "have", k } satisfies WorkerIn);
    holdBackground = (d) => w.postMessage({ type: d > 0 ? "pause" : "resume" } satisfies WorkerIn);
    let firstIn = () => {};
    let firstFailed = (_e: Error) => {};
    const first = new Promise<void>((resolve, reject) => {
      firstIn = resolve;
      firstFailed = reject;
    });
    const done = new Promise<void>((resolve, reject) => {
      const fail = (e: Error) => {
        firstFailed(e);
        reject(e);
      };
      w.onmessage = (e: MessageEvent<WorkerOut>) => {
        const m = e.data;
        if (m.type === "chunk") {
          if (!rec.blocks[m.k]) {
            m.decoded.block = SampleBlock.revive(m.decoded.block);
            rec.addDecoded(m.k, m.decoded);
            onProgress();
          }
          if (m.k === 0) firstIn();
        } else {
          w.terminate();
          if (m.type === "done") resolve();
          else fail(new Error(m.message));
        }
      };
      w.onerror = (e) => fail(new Error(e.message || "the recording's worker failed"));
      const req: WorkerIn = {
        type: "load",
        url: new URL(url, location.href).href,
        chunks: chunks.map((c) => ({ offset: Number(c.offset), length: Number(c.length) })),
        topics: [...topics],
        t0_ns: String(t0),
        from: 0,
        lead: 1,
        batch: BATCH,
      };
      w.postMessage(req);
    });
    return { first, done };
  }
  done.catch((e) => console.error(`the recording did not load: ${(e as Error).message}`));
  return { recording: rec, indexed: true, done, need: (t_s) => fetchOne(rec.chunkAt(t_s)) };
}

async function openStreamed(url: string, onProgress: () => void): Promise<Loaded> {
  const r = await apiFetch(url);
  if (!r.ok || !r.body) throw new Error(`the recording could not be fetched (status ${r.status})`);
  const stream = new McapStreamReader({ decompressHandlers: { zstd: (b, n) => decompressChunk("zstd", b, Number(n)) } });
  const topics = new Map<number, string>();
  const reader = r.body.getReader();
  // A stream has no chunk index: each second of samples is a block of its own.
  let rec: Recording | null = null;
  let pending: RawMessage[] = [];
  let pendingStart = 0n;
  const blocks: Array<{ start_ns: bigint; end_ns: bigint; messages: RawMessage[] }> = [];
  let t0: bigint | null = null;
  let last = 0n;
  let finished = false;
  const flush = () => {
    if (pending.length) blocks.push({ start_ns: pendingStart, end_ns: last, messages: pending });
    pending = [];
  };
  for (;;) {
    const { value, done } = await reader.read();
    if (value) {
      try {
        stream.append(value);
        for (let rec2; (rec2 = stream.nextRecord()); ) {
          if (rec2.type === "Channel") topics.set(rec2.id, rec2.topic);
          else if (rec2.type === "Message") {
            const m: RawMessage = { topic: topics.get(rec2.channelId) ?? "", logTimeNs: rec2.logTime, data: rec2.data };
            t0 ??= m.logTimeNs;
            if (!pending.length) pendingStart = m.logTimeNs;
            last = m.logTimeNs > last ? m.logTimeNs : last;
            pending.push(m);
            if (m.logTimeNs - pendingStart >= 1_000_000_000n) flush();
          } else if (rec2.type === "Footer") finished = true;
        }
      } catch (e) {
        // A torn end (the session is still being written, or crashed): keep what was read.
        console.warn(`the recording ends early: ${(e as Error).message}`);
        break;
      }
    }
    if (done || finished) break;
  }
  flush();
  rec = new Recording(t0 ?? 0n, blocks, Number(last - (t0 ?? 0n)) / 1e9);
  blocks.forEach((b, k) => rec!.addChunk(k, b.messages));
  onProgress();
  const all = Promise.resolve();
  return { recording: rec, indexed: false, done: all, need: () => all };
}

/** Gives the main thread back (a task boundary, faster than setTimeout's clamp). */
function yieldToMain(): Promise<void> {
  return new Promise((resolve) => {
    const ch = new MessageChannel();
    ch.port1.onmessage = () => resolve();
    ch.port2.postMessage(null);
  });
}
