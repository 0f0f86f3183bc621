//! Main-thread script time per animation frame, for scripts/bench-web: every entry point the app
//! has (the frame callback, socket messages, keys) adds its time to the frame it falls in. Off
//! unless the page's URL has `?perf`; then the figures are readable at `window.__tuohy.perf` (`hook.ts`).

export class FramePerf {
  readonly frames: number[] = [];
  /** Each draw's time in the 3D renderer, ms (in its worker when it has one: not the page's). */
  readonly draws: number[] = [];
  /** Total ms per entry point, to see where the time goes. */
  readonly totals: Record<string, number> = {};
  private pending = 0;

  constructor(readonly enabled: boolean) {}

  /** Times `f` as script work belonging to the next frame. */
  time<T>(f: () => T, label = "other"): T {
    if (!this.enabled) return f();
    const t0 = performance.now();
    try {
      return f();
    } finally {
      const d = performance.now() - t0;
      this.pending += d;
      this.totals[label] = (this.totals[label] ?? 0) + d;
    }
  }

  /** Times a part of the frame callback (counted in the frame already; only the totals). */
  part(label: string, f: () => void): void {
    if (!this.enabled) return f();
    const t0 = performance.now();
    f();
    this.totals[label] = (this.totals[label] ?? 0) + performance.now() - t0;
  }

  /** Records a draw's time in the 3D renderer. */
  draw(ms: number): void {
    if (!this.enabled) return;
    this.draws.push(ms);
    if (this.draws.length > 100_000) this.draws.splice(0, 50_000);
  }

  /** Times the frame callback itself and closes the frame. */
  frame(f: () => void): void {
    if (!this.enabled) return f();
    const t0 = performance.now();
    try {
      f();
    } finally {
      const d = performance.now() - t0;
      this.totals.frame = (this.totals.frame ?? 0) + d;
      this.frames.push(this.pending + d);
      this.pending = 0;
      if (this.frames.length > 100_000) this.frames.splice(0, 50_000);
    }
  }
}
