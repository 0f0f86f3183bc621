//! The lumbar spine L1-L5 and the sacrum, built procedurally from boxes and cylinders at the
//! depths of the patient's scaled stack: spinous processes (sloping, so a needle at about 12
//! degrees runs down the interspace), laminae at the ligamentum flavum, pedicles, transverse
//! processes, bodies and discs. L3 and L4 are tinted and labelled for the tutorial.

import {
  BoxGeometry,
  CanvasTexture,
  CylinderGeometry,
  DoubleSide,
  Group,
  Matrix4,
  Mesh,
  MeshStandardMaterial,
  SRGBColorSpace,
  Sprite,
  SpriteMaterial,
  type BufferGeometry,
  type Material,
  type Plane,
} from "three";
import { layerTop, type LayerSpan, type SpineGeometry } from "../anatomy";
import type { PatientView } from "../net/protocol";
import { mergeGeometries } from "three/examples/jsm/utils/BufferGeometryUtils.js";
import type { Frame, SceneLayer } from "./layer";

/** The depths (mm, positive inwards) the spine is built at, from a stack. */
export function spineDepths(spans: readonly LayerSpan[]) {
  const get = (n: string, fallback: number) => {
    const v = layerTop(spans, n);
    return Number.isFinite(v) ? v : fallback;
  };
  const processTip = get("interspinous_ligament", 13);
  const laminaTop = get("ligamentum_flavum", 39);
  const canalTop = get("epidural_space", 42);
  const last = spans[spans.length - 1];
  const bodyTop = get("bone", last ? last.bottom_mm : canalTop + 30);
  return { processTip, laminaTop, canalTop, bodyTop };
}

function labelSprite(text: string, color: string): Sprite {
  // The renderer may run in a worker, which has no document.
  const c = typeof document === "undefined" ? new OffscreenCanvas(128, 64) : Object.assign(document.createElement("canvas"), { width: 128, height: 64 });
  const g = c.getContext("2d");
  if (g) {
    g.font = "bold 44px system-ui, sans-serif";
    g.textAlign = "center";
    g.textBaseline = "middle";
    g.lineWidth = 6;
    g.strokeStyle = "rgba(0,0,0,0.6)";
    g.strokeText(text, 64, 34);
    g.fillStyle = color;
    g.fillText(text, 64, 34);
  }
  const t = new CanvasTexture(c);
  t.colorSpace = SRGBColorSpace;
  const s = new Sprite(new SpriteMaterial({ map: t, depthTest: false, transparent: true }));
  s.scale.set(24, 12, 1);
  s.renderOrder = 50;
  return s;
}

export class SpineLayer implements SceneLayer {
  readonly object = new Group();
  private readonly bone: MeshStandardMaterial;
  private readonly marked: MeshStandardMaterial;
  private readonly disc: MeshStandardMaterial;
  private readonly labels = new Group();
  private owned: Array<BufferGeometry | Material> = [];

  constructor(clip: Plane[]) {
    this.bone = new MeshStandardMaterial({ color: 0xe6dfcc, roughness: 0.8, clippingPlanes: clip, side: DoubleSide });
    this.marked = new MeshStandardMaterial({ color: 0xd6e4f5, emissive: 0x1d3b66, emissiveIntensity: 0.45, roughness: 0.7, clippingPlanes: clip, side: DoubleSide });
    this.disc = new MeshStandardMaterial({ color: 0x9fb8c8, roughness: 0.9, clippingPlanes: clip });
    this.object.add(this.labels);
  }

  rebuild(_p: PatientView | null, spans: readonly LayerSpan[], spine: SpineGeometry): void {
    this.clear();
    const layers = spineDepths(spans);
    const slope = spine.slope;
    for (const pr of spine.processes) {
      const v = pr.vertebra;
      const y0 = pr.y_mm;
      // The server's process depths when it gave them, the layers' otherwise.
      const d = { ...layers, processTip: pr.tip_depth_mm ?? layers.processTip, laminaTop: pr.base_depth_mm ?? layers.laminaTop };
      const SPINOUS_HEIGHT_MM = pr.height_mm;
      const mat = pr.marked ? this.marked : this.bone;
      const vert = new Group();
      // Spinous process: from its tip under the supraspinous ligament to the lamina, sheared so its
      // centre moves towards the head with depth.
      const h = d.laminaTop - d.processTip + 4;
      const sp = new BoxGeometry(pr.width_mm, SPINOUS_HEIGHT_MM, h);
      // Shear: y += slope * (depth) where depth = -z; the box spans z in [-h/2, h/2].
      sp.applyMatrix4(new Matrix4().set(1, 0, 0, 0, 0, 1, -slope, 0, 0, 0, 1, 0, 0, 0, 0, 1));
      const spMesh = new Mesh(sp, mat);
      const zc = -(d.processTip + h / 2);
      spMesh.position.set(0, y0 + slope * (d.processTip + h / 2), zc);
      vert.add(spMesh);
      // Laminae: a plate either side of the midline at the flavum's depth, leaving the interlaminar gap.
      const lamY = y0 + slope * d.laminaTop;
      const lamT = Math.max(4, d.canalTop - d.laminaTop + 2);
      const lam = new BoxGeometry(56, SPINOUS_HEIGHT_MM + 2, lamT);
      const lamMesh = new Mesh(lam, mat);
      lamMesh.position.set(0, lamY, -(d.laminaTop + lamT / 2));
      vert.add(lamMesh);
      // Transverse processes.
      const tp = new BoxGeometry(34, 10, 8);
      for (const side of [-1, 1]) {
        const m = new Mesh(tp, mat);
        m.position.set(side * 42, lamY, -(d.laminaTop + lamT + 6));
        vert.add(m);
      }
      // Pedicles to the body, around the canal.
      const canalDepth = Math.max(12, d.bodyTop - d.canalTop);
      const ped = new BoxGeometry(7, 12, canalDepth);
      for (const side of [-1, 1]) {
        const m = new Mesh(ped, mat);
        m.position.set(side * 15, lamY + slope * canalDepth * 0.5, -(d.canalTop + canalDepth / 2));
        vert.add(m);
      }
      // The body: an elliptic cylinder along y.
      const body = new CylinderGeometry(22, 22, 27, 28);
      body.scale(1, 1, 0.75);
      const bm = new Mesh(body, mat);
      bm.position.set(0, y0 + slope * d.bodyTop, -(d.bodyTop + 16.5));
      vert.add(bm);
      // The disc below it.
      if (pr !== spine.processes[spine.processes.length - 1]) {
        const disc = new CylinderGeometry(21, 21, 8, 28);
        disc.scale(1, 1, 0.75);
        const dm = new Mesh(disc, this.disc);
        dm.position.set(0, y0 - 18 + slope * d.bodyTop, -(d.bodyTop + 16.5));
        vert.add(dm);
        this.owned.push(disc);
      }
      this.owned.push(sp, lam, tp, ped, body);
      this.object.add(vert);
      const label = labelSprite(v, pr.marked ? "#9cc7ff" : "#f0ede4");
      label.position.set(-34, y0 + slope * d.processTip, -d.processTip + 4);
      this.labels.add(label);
    }
    // The sacrum: a tapered wedge below L5, tilted back.
    const sac = new CylinderGeometry(38, 14, 95, 4, 1);
    sac.rotateY(Math.PI / 4);
    sac.scale(1.2, 1, 0.45);
    const sm = new Mesh(sac, this.bone);
    const lowest = spine.processes[spine.processes.length - 1]?.y_mm ?? -54;
    sm.position.set(0, lowest - 78 + slope * layers.bodyTop, -(layers.processTip + 22));
    sm.rotation.x = -0.5;
    this.object.add(sm);
    this.owned.push(sac);
    this.merge();
  }

  /** One mesh per material instead of ~45: the spine is static, draw calls are what cost. */
  private merge(): void {
    this.object.updateMatrixWorld(true);
    const inv = new Matrix4().copy(this.object.matrixWorld).invert();
    const byMat = new Map<Material, BufferGeometry[]>();
    const meshes: Mesh[] = [];
    this.object.traverse((o) => {
      if (o instanceof Mesh) meshes.push(o);
    });
    for (const m of meshes) {
      const g = (m.geometry as BufferGeometry).clone().applyMatrix4(new Matrix4().multiplyMatrices(inv, m.matrixWorld));
      const mat = m.material as Material;
      (byMat.get(mat) ?? byMat.set(mat, []).get(mat)!).push(g.index ? g.toNonIndexed() : g);
      if (g.index) g.dispose();
    }
    for (const c of [...this.object.children]) if (c !== this.labels) this.object.remove(c);
    for (const o of this.owned) o.dispose();
    this.owned = [];
    for (const [mat, geos] of byMat) {
      const merged = mergeGeometries(geos, false);
      for (const g of geos) g.dispose();
      if (!merged) continue;
      this.owned.push(merged);
      this.object.add(new Mesh(merged, mat));
    }
  }

  update(f: Frame): void {
    this.labels.visible = f.aids.labels;
  }

  private clear(): void {
    for (const o of this.owned) o.dispose();
    this.owned = [];
    for (const s of this.labels.children as Sprite[]) {
      s.material.map?.dispose();
      s.material.dispose();
    }
    this.labels.clear();
    for (const c of [...this.object.children]) if (c !== this.labels) this.object.remove(c);
  }

  dispose(): void {
    this.clear();
    this.bone.dispose();
    this.marked.dispose();
    this.disc.dispose();
  }
}
