//! The trainer's marks in the scene: the trainee's mark on the skin (a cross where the server
//! says), and the catheter, a thin tube along the needle's track from outside the skin to as far
//! past the needle's tip as the server says it is threaded (red with blood in it). Inside the
//! needle it is hidden by the shaft; once the needle is out it shows along the whole track.

import { CylinderGeometry, Group, Mesh, MeshBasicMaterial, Quaternion, Vector3 } from "three";
import type { Frame, SceneLayer } from "./layer";

const UP = new Vector3(0, 1, 0);

export class MarksLayer implements SceneLayer {
  readonly object = new Group();
  private readonly tubeGeo = new CylinderGeometry(0.45, 0.45, 1, 8);
  private readonly barGeo = new CylinderGeometry(0.5, 0.5, 9, 6);
  private readonly cathMat = new MeshBasicMaterial({ color: 0xf0f6fc });
  private readonly markMat = new MeshBasicMaterial({ color: 0x8957e5, depthTest: false });
  private readonly catheter = new Mesh(this.tubeGeo, this.cathMat);
  private readonly mark = new Group();
  private readonly a = new Vector3();
  private readonly b = new Vector3();
  private readonly q = new Quaternion();

  constructor() {
    this.tubeGeo.translate(0, 0.5, 0); // from its base (0) to its end (1) along +y
    for (const r of [Math.PI / 4, -Math.PI / 4]) {
      const bar = new Mesh(this.barGeo, this.markMat);
      bar.rotation.z = r;
      bar.renderOrder = 55;
      this.mark.add(bar);
    }
    this.catheter.renderOrder = 45;
    this.catheter.name = "catheter";
    this.mark.name = "skin mark";
    this.object.add(this.catheter, this.mark);
  }

  update(f: Frame): void {
    const t = f.trainer;
    const m = t?.mark_mm;
    this.mark.visible = !!m;
    if (m) this.mark.position.set(m[0], m[1], 0.6);
    const c = t?.catheter ?? null;
    this.catheter.visible = !!c;
    if (!t || !c) return;
    this.cathMat.color.setHex(t.blood ? 0xf85149 : 0xf0f6fc);
    this.a.set(...c.from);
    this.b.set(...c.to).sub(this.a);
    const l = this.b.length();
    this.catheter.position.copy(this.a);
    this.q.setFromUnitVectors(UP, this.b.normalize());
    this.catheter.quaternion.copy(this.q);
    this.catheter.scale.set(1, Math.max(0.01, l), 1);
  }

  dispose(): void {
    this.tubeGeo.dispose();
    this.barGeo.dispose();
    this.cathMat.dispose();
    this.markMat.dispose();
  }
}
