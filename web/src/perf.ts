//! Main-thread script time per animation frame, for scripts/bench-web: every entry point the app
//! has (the frame callback, socket messages, keys) adds its time to the frame it falls in. Off
//! unless the page's URL has `?perf`; then the figures are readable at `window.__tuohyPerf`.

export class FramePerf {
  readonly frames: number[] = [];
  private pending = 0;

  constructor(readonly enabled: boolean) {}

  /** Times `f` as script work belonging to the next frame. */
  time<T>(f: () => T): T {
    if (!this.enabled) return f();
    const t0 = performance.now();
    try {
      return f();
    } finally {
      this.pending += performance.now() - t0;
    }
  }

  /** Times the frame callback itself and closes the frame. */
  frame(f: () => void): void {
    if (!this.enabled) return f();
    const t0 = performance.now();
    try {
      f();
    } finally {
      this.frames.push(this.pending + performance.now() - t0);
      this.pending = 0;
      if (this.frames.length > 100_000) this.frames.splice(0, 50_000);
    }
  }
}
