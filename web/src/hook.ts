//! The page's one global, `window.__tuohy`: the handle the browser tests
//! (`tests/browser/*.e2e.mjs`) and the benchmarks (`tests/browser/bench*.mjs`, run by
//! scripts/bench-web and scripts/bench-playback) read.
//! The app itself never reads it. Its entries, each set by its owner and removed when disposed:
//! - `scene`: the 3D view (`SceneView`: `drawsIn`, `drawn`, `whenDrawn()`, `built`, `back`, `shown`);
//! - `perf`: the live page's frame timings (`FramePerf`), only with `?perf`;
//! - `player`: the player's controls and timings (`PlayerHooks`), once the recording's first chunk is in.

import type { PlayerHooks } from "./playback/player";
import type { FramePerf } from "./perf";
import type { SceneView } from "./scene/view";

export interface TestHook {
  scene?: SceneView;
  perf?: FramePerf;
  player?: PlayerHooks;
}

declare global {
  interface Window {
    __tuohy?: TestHook;
  }
}

/** Sets `window.__tuohy[key]`; the function returned removes it again (if it is still this one). */
export function expose<K extends keyof TestHook>(key: K, value: NonNullable<TestHook[K]>): () => void {
  const hook = (window.__tuohy ??= {});
  hook[key] = value;
  return () => {
    if (hook[key] === value) delete hook[key];
  };
}
