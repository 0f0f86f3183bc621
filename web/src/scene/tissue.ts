//! The tissue layers at the insertion site (section 6.2): one cylinder per layer of the
//! patient's scaled stack, along the insertion track from the point where the needle met the
//! skin, each with its procedural texture; a punctured layer turns transparent, the layer at the
//! tip glows softly.

import {
  CylinderGeometry,
  DoubleSide,
  Group,
  Mesh,
  MeshStandardMaterial,
  Quaternion,
  Vector3,
  type Plane,
  type Texture,
} from "three";
import type { LayerSpan } from "../anatomy";
import type { PatientView } from "../net/protocol";
import type { Frame, SceneLayer } from "./layer";
import { tissueTexture } from "./textures";

/** The column's radius, mm (the thesis's cylinders are a little wider than the needle's reach). */
export const COLUMN_RADIUS_MM = 11;
/** How deep the column is drawn past the stack's last top, mm. */
const LAST_LAYER_MM = 12;

interface Slab {
  span: LayerSpan;
  mesh: Mesh<CylinderGeometry, MeshStandardMaterial>;
  tex: Texture;
}

const DOWN = new Vector3(0, -1, 0);

export class TissueLayer implements SceneLayer {
  readonly object = new Group();
  private slabs: Slab[] = [];
  private readonly q = new Quaternion();
  private readonly v = new Vector3();
  /** The layer at the tip glows (pulses) while the layers are shown. */
  private glowing = false;

  constructor(private readonly clip: Plane[]) {}

  rebuild(_p: PatientView | null, spans: readonly LayerSpan[]): void {
    this.clear();
    for (const span of spans) {
      const th = span.name === "bone" ? LAST_LAYER_MM : span.thickness_mm;
      const geo = new CylinderGeometry(COLUMN_RADIUS_MM, COLUMN_RADIUS_MM, th, 40, 1, false);
      geo.translate(0, -(span.top_mm + th / 2), 0);
      const tex = tissueTexture(span.name, span.color);
      tex.repeat.set(3, Math.max(1, th / 6));
      const mat = new MeshStandardMaterial({
        map: tex,
        transparent: true,
        opacity: 0.92,
        roughness: 0.75,
        emissive: span.color,
        emissiveIntensity: 0,
        clippingPlanes: this.clip,
        depthWrite: true,
        side: DoubleSide,
      });
      const mesh = new Mesh(geo, mat);
      mesh.renderOrder = 5;
      this.object.add(mesh);
      this.slabs.push({ span, mesh, tex });
    }
  }

  update(f: Frame): void {
    this.object.visible = f.aids.layers;
    this.glowing = false;
    if (!f.aids.layers) return;
    // Along the track once the needle is in; at the site, straight in, before.
    const entry = f.track?.entry ?? [0, 0, 0];
    const dir = f.track?.dir ?? [0, 0, -1];
    this.object.position.set(entry[0], entry[1], entry[2]);
    this.q.setFromUnitVectors(DOWN, this.v.set(dir[0], dir[1], dir[2]).normalize());
    this.object.quaternion.copy(this.q);
    const s = f.sample;
    const front = s && f.track ? s.front_mm : 0;
    for (const slab of this.slabs) {
      const punctured = front >= slab.span.bottom_mm;
      const here = !!s && s.in_tissue && s.layer === slab.span.name;
      const m = slab.mesh.material;
      const opacity = punctured ? 0.16 : here ? 0.75 : 0.92;
      if (m.opacity !== opacity) {
        m.opacity = opacity;
        m.depthWrite = opacity > 0.5;
      }
      m.emissiveIntensity = here ? 0.25 + 0.08 * Math.sin(f.t * 4) : 0;
      if (here) this.glowing = true;
    }
  }

  animating(): boolean {
    return this.glowing;
  }

  private clear(): void {
    for (const s of this.slabs) {
      s.mesh.geometry.dispose();
      s.mesh.material.dispose();
      s.tex.dispose();
      this.object.remove(s.mesh);
    }
    this.slabs = [];
  }

  dispose(): void {
    this.clear();
  }
}
