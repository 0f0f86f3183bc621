//! The recording's background load, off the main thread: fetches the chunks in order by Range
//! requests (the first `lead` alone, for the first frame, then a batch at a time), decodes each
//! (zstd, the samples into typed arrays) and transfers the block to the page. The page decodes a
//! seek's chunk itself; it says which chunks it has so the worker skips them.

import { chunkMessages, decodeMessages } from "./recording";

export interface LoadRequest {
  type: "load";
  url: string;
  /** Each chunk's offset and length in the file. */
  chunks: Array<{ offset: number; length: number }>;
  topics: Array<[number, string]>;
  /** The recording's start, ns, as a decimal string (a bigint does not clone everywhere). */
  t0_ns: string;
  from: number;
  /** How many chunks from `from` to fetch alone, before the batches (the first frame's). */
  lead: number;
  batch: number;
}
export type WorkerIn = LoadRequest | { type: "have"; k: number } | { type: "pause" } | { type: "resume" };
export type WorkerOut = { type: "chunk"; k: number; decoded: ReturnType<typeof decodeMessages> } | { type: "done" } | { type: "error"; message: string };

const have = new Set<number>();
/** Paused while the page loads a seek's chunk: on two cores, the seek gets one to itself. */
let paused = 0;
let resume: () => void = () => {};
const running = () => (paused > 0 ? new Promise<void>((r) => (resume = r)) : Promise.resolve());
const post = (m: WorkerOut, transfer: Transferable[] = []) => (self as unknown as Worker).postMessage(m, transfer);

async function load(r: LoadRequest): Promise<void> {
  const topics = new Map(r.topics);
  const t0 = BigInt(r.t0_ns);
  for (let k = r.from, size = r.lead > 0 ? r.lead : r.batch; k < r.chunks.length; k += size, size = r.batch) {
    const last = Math.min(r.chunks.length, k + size) - 1;
    let from = k;
    while (from <= last && have.has(from)) from++;
    if (from > last) continue;
    const a = r.chunks[from]!.offset;
    const z = r.chunks[last]!.offset + r.chunks[last]!.length;
    const res = await fetch(r.url, { credentials: "same-origin", headers: { range: `bytes=${a}-${z - 1}` } });
    if (res.status !== 206) throw new Error(`a range of the recording came back with status ${res.status}, not 206`);
    const bytes = new Uint8Array(await res.arrayBuffer());
    for (let j = from; j <= last; j++) {
      await running();
      if (have.has(j)) continue;
      const c = r.chunks[j]!;
      const o = c.offset - a;
      const decoded = decodeMessages(chunkMessages(bytes.subarray(o, o + c.length), topics), t0);
      have.add(j);
      post({ type: "chunk", k: j, decoded }, decoded.block.buffers());
    }
  }
}

self.onmessage = (e: MessageEvent<WorkerIn>) => {
  const m = e.data;
  if (m.type === "have") have.add(m.k);
  else if (m.type === "pause") paused++;
  else if (m.type === "resume") {
    paused = Math.max(0, paused - 1);
    if (!paused) resume();
  } else
    load(m).then(
      () => post({ type: "done" }),
      (err: Error) => post({ type: "error", message: err.message }),
    );
};
