//! The 3D renderer's worker: a `SceneCore` on the page's canvas, transferred as an OffscreenCanvas,
//! so WebGL (on a software rasteriser, most of a frame) never holds up the page's main thread.
//! It answers every draw with `drawn` (its time and whether a layer animates), which is also the
//! page's cue to send the next one: at most one draw is in flight.

import { SceneCore } from "./core";
import type { ToWorker, FromWorker } from "./messages";

let core: SceneCore | null = null;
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
        core?.setPosture(m.posture);
        return;
      case "preset":
        core?.setPreset(m.preset);
        return;
      case "rebuild":
        core?.rebuild(m.patient, m.spans, m.spine);
        return;
      case "draw": {
        if (!core) return;
        const t0 = performance.now();
        core.draw(m.frame, m.camera, m.width, m.height);
        post({ kind: "drawn", ms: performance.now() - t0, animating: core.animating() });
        return;
      }
      case "dispose":
        core?.dispose();
        core = null;
        return;
    }
  } catch (err) {
    post({ kind: "error", message: (err as Error).message ?? String(err) });
  }
};
