//! The 3D renderer's worker: a `SceneCore` on the page's canvas, transferred as an OffscreenCanvas,
//! so WebGL (on a software rasteriser, most of a frame) never holds up the page's main thread.
//! It answers every draw with `drawn` (its time and whether a layer animates), which is also the
//! page's cue to send the next one: at most one draw is in flight.

import { SceneCore } from "./core";
import type { ToWorker, FromWorker } from "./messages";

let core: SceneCore | null = null;
/** The recorded paths' points, sent as they load (a draw names them by role, without them). */
const paths = new Map<string, { points: Float32Array; count: number }>();

function appendPath(role: string, reset: boolean, offset: number, points: Float32Array): void {
  let p = paths.get(role);
  if (!p || reset) {
    p = { points: new Float32Array(Math.max(3 * 4096, points.length)), count: 0 };
    paths.set(role, p);
  }
  const end = offset * 3 + points.length;
  if (end > p.points.length) {
    const grown = new Float32Array(Math.max(end, p.points.length * 2));
    grown.set(p.points.subarray(0, p.count * 3));
    p.points = grown;
  }
  p.points.set(points, offset * 3);
  p.count = Math.max(p.count, end / 3);
}
const post = (m: FromWorker) => (self as unknown as Worker).postMessage(m);

self.onmessage = (e: MessageEvent<ToWorker>) => {
  const m = e.data;
  try {
    switch (m.kind) {
      case "init":
        core = new SceneCore(m.canvas, m.software, m.pixelRatio);
        post({ kind: "ready" });
        return;
      case "posture":
      case "preset":
        core?.apply(m);
        return;
      case "rebuild":
        if (!core) return;
        core.apply(m);
        post({ kind: "built", spine: core.spineBuilt, back: core.backBuilt });
        return;
      case "draw": {
        if (!core) return;
        for (const d of m.frame.paths ?? []) d.positions = paths.get(d.role)?.points ?? new Float32Array(0);
        const t0 = performance.now();
        core.draw(m.frame, m.camera, m.width, m.height);
        post({ kind: "drawn", seq: m.seq, ms: performance.now() - t0, animating: core.animating(), shown: core.shown() });
        return;
      }
      case "path":
        appendPath(m.role, m.reset, m.offset, m.points);
        return;
      case "precompile":
        void (core?.precompile(m.frame) ?? Promise.resolve()).then(() => post({ kind: "compiled" }));
        return;
      case "dispose":
        core?.dispose();
        core = null;
        return;
    }
  } catch (err) {
    post({ kind: "error", message: (err as Error).message ?? String(err) });
  }
};
