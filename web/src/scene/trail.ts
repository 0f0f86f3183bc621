//! The needle tip's trail on the current track: a line through its recent positions, in a
//! buffer allocated once.

import { BufferAttribute, BufferGeometry, Line, LineBasicMaterial } from "three";
import type { Frame, SceneLayer } from "./layer";

const MAX = 4096;

export class TrailLayer implements SceneLayer {
  private readonly geo = new BufferGeometry();
  private readonly pos = new Float32Array(MAX * 3);
  private readonly mat = new LineBasicMaterial({ color: 0xff7b72, transparent: true, opacity: 0.9, depthTest: false });
  readonly object: Line;
  private n = 0;
  private lastTick = -1;

  constructor() {
    this.geo.setAttribute("position", new BufferAttribute(this.pos, 3));
    this.geo.setDrawRange(0, 0);
    this.object = new Line(this.geo, this.mat);
    this.object.frustumCulled = false;
    this.object.renderOrder = 40;
  }

  clear(): void {
    this.n = 0;
    this.geo.setDrawRange(0, 0);
  }

  update(f: Frame): void {
    this.object.visible = f.aids.trail;
    const s = f.sample;
    if (!s || s.tick === this.lastTick) return;
    this.lastTick = s.tick;
    if (!f.track) {
      if (this.n) this.clear();
      return;
    }
    const [x, y, z] = s.tip_mm;
    if (this.n > 0) {
      const i = (this.n - 1) * 3;
      if (Math.hypot(this.pos[i]! - x, this.pos[i + 1]! - y, this.pos[i + 2]! - z) < 0.2) return;
    }
    if (this.n === MAX) {
      this.pos.copyWithin(0, 3);
      this.n--;
    }
    this.pos.set([x, y, z], this.n * 3);
    this.n++;
    const a = this.geo.getAttribute("position") as BufferAttribute;
    a.needsUpdate = true;
    this.geo.setDrawRange(0, this.n);
  }

  dispose(): void {
    this.geo.dispose();
    this.mat.dispose();
  }
}
