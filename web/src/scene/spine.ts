//! The lumbar spine the scene draws. With the session's bone (`spine.bones`, the pieces the model
//! feels) each box is a rounded box and each capsule a capsule, where the model has them, with
//! the discs between the bodies (drawn only: the model feels bone, not disc). Without them (before
//! a session, a recording from before the model's spine) the procedural spine L1-L5 and the
//! sacrum, built from boxes and cylinders at the depths of the patient's scaled stack: spinous
//! processes (sloping, so a needle at about 12 degrees runs down the interspace), laminae at the
//! ligamentum flavum, pedicles, transverse processes, bodies and discs. L3 and L4 are tinted and
//! labelled for the tutorial either way; one merged mesh per material.

import {
  BoxGeometry,
  CanvasTexture,
  CapsuleGeometry,
  CylinderGeometry,
  DoubleSide,
  Group,
  Matrix4,
  Mesh,
  MeshStandardMaterial,
  Quaternion,
  SRGBColorSpace,
  Sprite,
  SpriteMaterial,
  type BufferGeometry,
  Vector3,
  type Material,
  type Plane,
} from "three";
import { RoundedBoxGeometry } from "three/examples/jsm/geometries/RoundedBoxGeometry.js";
import { mergeGeometries } from "three/examples/jsm/utils/BufferGeometryUtils.js";
import { layerTop, markedVertebrae, type LayerSpan, type SpineGeometry } from "../anatomy";
import { pieceTop, type BonePiece, type BoneShape } from "../bones";
import type { PatientView } from "../net/protocol";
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

/**
 * How far a box's edges are rounded: 45 % of its smallest half extent, at most 3 mm, so that it
 * reads as bone, not as a crate; the rounding stays inside the piece's extents.
 */
export function boxRoundMm(half_mm: readonly [number, number, number]): number {
  return Math.min(3, 0.45 * Math.min(...half_mm));
}
/** A capsule's rings per cap and faces around. */
const CAPSULE_CAP_SEGMENTS = 4;
const CAPSULE_RADIAL_SEGMENTS = 16;

type Box = Extract<BoneShape, { kind: "box" }>;

/**
 * A piece's geometry in the patient frame: a box as a rounded box whose extents are the piece's
 * (rounding stays inside them) with its centre and axes, a capsule along its segment.
 */
export function pieceGeometry(shape: BoneShape): BufferGeometry {
  if (shape.kind === "box") {
    const [hx, hy, hz] = shape.half_extents_mm;
    const g = new RoundedBoxGeometry(2 * hx, 2 * hy, 2 * hz, 2, boxRoundMm(shape.half_extents_mm));
    const [ax, ay, az] = shape.axes.map((a) => new Vector3(...a)) as [Vector3, Vector3, Vector3];
    // A left-handed set of axes would mirror the mesh and turn its faces inside out; the box is
    // symmetric, so its z axis reversed is the same box.
    if (new Vector3().crossVectors(ax, ay).dot(az) < 0) az.negate();
    g.applyMatrix4(new Matrix4().makeBasis(ax, ay, az).setPosition(...shape.centre_mm));
    return g;
  }
  const a = new Vector3(...shape.a_mm);
  const b = new Vector3(...shape.b_mm);
  const axis = new Vector3().subVectors(b, a);
  const length = axis.length();
  const g = new CapsuleGeometry(shape.radius_mm, length, CAPSULE_CAP_SEGMENTS, CAPSULE_RADIAL_SEGMENTS);
  const q = length > 1e-9 ? new Quaternion().setFromUnitVectors(new Vector3(0, 1, 0), axis.divideScalar(length)) : new Quaternion();
  g.applyMatrix4(new Matrix4().compose(a.clone().add(b).multiplyScalar(0.5), q, new Vector3(1, 1, 1)));
  return g;
}

const VERTEBRA_ORDER = ["L1", "L2", "L3", "L4", "L5", "S1"];

/**
 * The discs between the vertebral bodies (and L5's and the sacrum's, S1's box furthest from the
 * back): boxes filling each gap, a little narrower than the bodies. Drawn only, not felt.
 */
export function discBoxes(bones: readonly BonePiece[]): Box[] {
  const bodies: Box[] = [];
  for (const v of VERTEBRA_ORDER) {
    const own: Box[] = [];
    for (const b of bones) if (b.vertebra === v && b.shape.kind === "box" && (b.bone === "vertebral_body" || b.bone === "sacrum")) own.push(b.shape);
    // S1 has two boxes: its lamina's and, furthest from the back, its body's.
    const body = own.reduce<Box | null>((best, b) => (!best || b.centre_mm[2] < best.centre_mm[2] ? b : best), null);
    if (body) bodies.push(body);
  }
  const discs: Box[] = [];
  for (let i = 0; i + 1 < bodies.length; i++) {
    const up = bodies[i]!;
    const lo = bodies[i + 1]!;
    const ay = new Vector3(...up.axes[1]);
    // The upper body's lower face and the lower body's upper face, along the upper body's y axis.
    const bottom = new Vector3(...up.centre_mm).addScaledVector(ay, -up.half_extents_mm[1]);
    const top = new Vector3(...lo.centre_mm).addScaledVector(new Vector3(...lo.axes[1]), lo.half_extents_mm[1]);
    const gap = bottom.clone().sub(top).dot(ay);
    if (!(gap > 0.5)) continue;
    const centre = bottom.add(top).multiplyScalar(0.5);
    const hx = 0.97 * Math.min(up.half_extents_mm[0], lo.half_extents_mm[0]);
    const hz = 0.97 * Math.min(up.half_extents_mm[2], lo.half_extents_mm[2]);
    discs.push({ kind: "box", centre_mm: [centre.x, centre.y, centre.z], axes: up.axes, half_extents_mm: [hx, gap / 2, hz] });
  }
  return discs;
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

/** What the spine layer built: from the model's pieces or procedurally, its merged meshes, its labels. */
export interface SpineBuilt {
  source: "bones" | "procedural" | "none";
  /** Bone pieces drawn (from the model's; 0 for the procedural spine). */
  pieces: number;
  /** Meshes after the merge by material (one draw call each). */
  meshes: number;
  /** The vertebrae labelled, cephalad first. */
  labels: string[];
}

export class SpineLayer implements SceneLayer {
  readonly object = new Group();
  private readonly bone: MeshStandardMaterial;
  private readonly marked: MeshStandardMaterial;
  private readonly disc: MeshStandardMaterial;
  private readonly labels = new Group();
  private owned: Array<BufferGeometry | Material> = [];
  private stats: SpineBuilt = { source: "none", pieces: 0, meshes: 0, labels: [] };

  constructor(clip: Plane[]) {
    this.bone = new MeshStandardMaterial({ color: 0xe6dfcc, roughness: 0.8, clippingPlanes: clip, side: DoubleSide });
    this.marked = new MeshStandardMaterial({ color: 0xd6e4f5, emissive: 0x1d3b66, emissiveIntensity: 0.45, roughness: 0.7, clippingPlanes: clip, side: DoubleSide });
    this.disc = new MeshStandardMaterial({ color: 0x9fb8c8, roughness: 0.9, clippingPlanes: clip });
    this.object.add(this.labels);
  }

  rebuild(_p: PatientView | null, spans: readonly LayerSpan[], spine: SpineGeometry): void {
    this.clear();
    if (spine.bones.length) this.fromBones(spine);
    else this.procedural(spans, spine);
    this.merge();
  }

  /** What the spine is built of now, for the browser tests (through the view's `built`). */
  get built(): SpineBuilt {
    return { ...this.stats };
  }

  /** The model's pieces, each where the model has it. */
  private fromBones(spine: SpineGeometry): void {
    const marked = markedVertebrae(spine);
    for (const piece of spine.bones) {
      const g = pieceGeometry(piece.shape);
      this.owned.push(g);
      this.object.add(new Mesh(g, marked.has(piece.vertebra) ? this.marked : this.bone));
    }
    for (const d of discBoxes(spine.bones)) {
      const g = pieceGeometry(d);
      this.owned.push(g);
      this.object.add(new Mesh(g, this.disc));
    }
    // A label beside each spinous process's tip.
    const labelled: string[] = [];
    for (const piece of spine.bones) {
      if (typeof piece.bone !== "object") continue; // { spinous_process: i }
      const top = pieceTop(piece.shape);
      const label = labelSprite(piece.vertebra, marked.has(piece.vertebra) ? "#9cc7ff" : "#f0ede4");
      label.position.set(-34, top[1], top[2] + 4);
      this.labels.add(label);
      labelled.push(piece.vertebra);
    }
    this.stats = { source: "bones", pieces: spine.bones.length, meshes: 0, labels: labelled };
  }

  /** The procedural spine at the stack's depths (no bone pieces from the server). */
  private procedural(spans: readonly LayerSpan[], spine: SpineGeometry): void {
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
    this.stats = { source: "procedural", pieces: 0, meshes: 0, labels: spine.processes.map((p) => p.vertebra) };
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
    this.stats.meshes = this.object.children.length - 1;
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
    this.stats = { source: "none", pieces: 0, meshes: 0, labels: [] };
  }

  dispose(): void {
    this.clear();
    this.bone.dispose();
    this.marked.dispose();
    this.disc.dispose();
  }
}
