//! Where the catheter lies, from the server's length and the needle's track: its tip stays where
//! the Tuohy's tip was when it first came out of it (plus its length past the tip), while the
//! needle is taken over it and out; its body runs back along the track to a tail outside the skin.
//! Plain arithmetic: no DOM, no three.js.

import type { LiveSample } from "../net/protocol";

type V3 = [number, number, number];
/** The catheter's tail outside the skin, mm. */
export const TAIL_MM = 25;

export class CatheterTrack {
  private tip: V3 = [0, 0, 0];
  private dir: V3 = [0, 0, -1];
  private depth = 0;
  private anchored = false;

  /** The catheter from its tail outside the skin to its tip, or null while none is threaded. */
  update(s: LiveSample | null, beyondTipMm: number): { from: V3; to: V3 } | null {
    if (beyondTipMm <= 0) this.anchored = false;
    if (s && !this.anchored && s.in_tissue && s.tool === "tuohy") {
      this.tip = [...s.tip_mm];
      const n = Math.hypot(...s.direction) || 1;
      this.dir = [s.direction[0] / n, s.direction[1] / n, s.direction[2] / n];
      this.depth = Math.max(0, s.depth_mm);
    }
    if (beyondTipMm <= 0) return null;
    this.anchored = true;
    const at = (k: number): V3 => [this.tip[0] + this.dir[0] * k, this.tip[1] + this.dir[1] * k, this.tip[2] + this.dir[2] * k];
    return { from: at(-(this.depth + TAIL_MM)), to: at(beyondTipMm) };
  }
}
