//! The current insertion track: where the needle met the skin and the direction it went in,
//! from the samples (depth is measured along the insertion axis from the contact point, so the
//! contact point is tip - direction * depth). Settled after the first millimetre, dropped when
//! the needle leaves the skin.

import type { LiveSample } from "../net/protocol";

export interface TrackPose {
  entry: [number, number, number];
  dir: [number, number, number];
}

export class Track {
  pose: TrackPose | null = null;
  private settled = false;

  update(s: LiveSample | null): TrackPose | null {
    if (!s || !s.in_tissue) {
      this.pose = null;
      this.settled = false;
      return null;
    }
    if (!this.settled) {
      const d = Math.max(0, s.depth_mm);
      const [dx, dy, dz] = s.direction;
      this.pose = {
        entry: [s.tip_mm[0] - dx * d, s.tip_mm[1] - dy * d, s.tip_mm[2] - dz * d],
        dir: [dx, dy, dz],
      };
      if (d > 1) this.settled = true;
    }
    return this.pose;
  }
}
