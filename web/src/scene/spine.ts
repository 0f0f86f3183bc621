//! The lumbar spine the scene draws. With the session's bone (`spine.bones`, the pieces the model
//! feels) each box is a rounded box and each capsule a capsule, where the model has them, with
//! the discs between the bodies (drawn only: the model feels bone, not disc). Without them (before
//! a session, a recording from before the model's spine) the procedural spine L1-L5 and the
//! sacrum, built from boxes and cylinders at the depths of the patient's scaled stack: spinous
//! processes (sloping, so a needle at about 12 degrees runs down the interspace), laminae at the
//! ligamentum flavum, pedicles, transverse processes, bodies and discs. L3 and L4 are tinted and
//! labelled for the tutorial either way; one merged mesh per material.

import {
  BufferAttribute,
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
  BufferGeometry,
  Vector3,
  type Material,
  type Plane,
} from "three";
import { mergeGeometries } from "three/examples/jsm/utils/BufferGeometryUtils.js";
import { markedVertebrae, spineDepths, type LayerSpan, type SpineGeometry } from "../anatomy";
import { pieceTop, type BonePiece, type BoneShape } from "../bones";
import type { PatientView } from "../net/protocol";
import type { Frame, SceneLayer } from "./layer";

/**
 * How far a box's edges are rounded: 45 % of its smallest half extent, at most 3 mm, so that it
 * reads as bone, not as a crate; the rounding stays inside the piece's extents.
 */
export function boxRoundMm(half_mm: readonly [number, number, number]): number {
  return Math.min(3, 0.45 * Math.min(...half_mm));
}
/** A rounded box's segments per rounded edge (RoundedBoxGeometry's `segments`). */
const BOX_SEGMENTS = 2;
/** A capsule's rings per cap and faces around. */
const CAPSULE_CAP_SEGMENTS = 4;
const CAPSULE_RADIAL_SEGMENTS = 16;

type Box = Extract<BoneShape, { kind: "box" }>;

/**
 * A shape's mesh once, for every piece of that kind: per vertex the part that moves with the
 * piece's size (`corner`: a box's corner signs, a capsule's end) and the unit normal, which does
 * not; and the triangles. A piece's vertex is `corner * (its size less its rounding) + normal *
 * its rounding`, in its own axes: the rounded box of RoundedBoxGeometry (whose normals do not
 * depend on the size either) and three's capsule, without building a geometry per piece.
 */
interface Template {
  corner: Float32Array;
  normal: Float32Array;
  index: Uint16Array;
  vertices: number;
}

let boxTemplate: Template | null = null;
let capsuleTemplate: Template | null = null;

function template(g: BufferGeometry, corner: (p: Vector3, n: Vector3) => [number, number, number], normal: (p: Vector3, n: Vector3) => Vector3): Template {
  const pos = g.getAttribute("position");
  const nor = g.getAttribute("normal");
  const t: Template = { corner: new Float32Array(pos.count * 3), normal: new Float32Array(pos.count * 3), index: new Uint16Array(g.index!.array), vertices: pos.count };
  const p = new Vector3();
  const n = new Vector3();
  for (let i = 0; i < pos.count; i++) {
    p.fromBufferAttribute(pos, i);
    n.fromBufferAttribute(nor, i);
    t.corner.set(corner(p, n), i * 3);
    t.normal.set(normal(p, n).toArray(), i * 3);
  }
  g.dispose();
  return t;
}

/** The rounded box's template: a unit box of 2 x 2 + 1 segments a side, each vertex pushed out
 * from its corner's inner point, as RoundedBoxGeometry does (but indexed: a quarter of the vertices). */
function boxShape(): Template {
  const segments = 2 * BOX_SEGMENTS + 1;
  const half = 0.5 / segments;
  boxTemplate ??= template(
    new BoxGeometry(1, 1, 1, segments, segments, segments),
    (p) => [Math.sign(p.x), Math.sign(p.y), Math.sign(p.z)],
    (p) => new Vector3(p.x - Math.sign(p.x) * half, p.y - Math.sign(p.y) * half, p.z - Math.sign(p.z) * half).normalize(),
  );
  return boxTemplate;
}

/** The capsule's template: three's capsule of radius 1 whose caps' centres are at y = -1 and +1. */
function capsuleShape(): Template {
  capsuleTemplate ??= template(
    new CapsuleGeometry(1, 2, CAPSULE_CAP_SEGMENTS, CAPSULE_RADIAL_SEGMENTS),
    (p) => [0, Math.sign(p.y), 0],
    (_p, n) => n.clone(),
  );
  return capsuleTemplate;
}

/** How many vertices and indices a piece's mesh has. */
export function pieceSize(shape: BoneShape): { vertices: number; indices: number } {
  const t = shape.kind === "box" ? boxShape() : capsuleShape();
  return { vertices: t.vertices, indices: t.index.length };
}

/**
 * Writes a piece's mesh in the patient frame into `out` from vertex `at` (positions, normals and
 * indices; the indices at `indexAt`): a box as a rounded box whose extents are the piece's
 * (rounding stays inside them) with its centre and axes, a capsule along its segment.
 */
export function writePiece(shape: BoneShape, out: { position: Float32Array; normal: Float32Array; index: Uint32Array }, at: number, indexAt: number): void {
  let t: Template;
  /** The piece's frame: its centre, axes, the size its corners move by and its rounding. */
  const c = new Vector3();
  const ax = new Vector3();
  const ay = new Vector3();
  const az = new Vector3();
  const size = new Vector3();
  let round: number;
  if (shape.kind === "box") {
    t = boxShape();
    const h = shape.half_extents_mm;
    round = Math.min(boxRoundMm(h), h[0], h[1], h[2]);
    size.set(h[0] - round, h[1] - round, h[2] - round);
    c.fromArray(shape.centre_mm);
    ax.fromArray(shape.axes[0]);
    ay.fromArray(shape.axes[1]);
    az.fromArray(shape.axes[2]);
    // A left-handed set of axes would mirror the mesh and turn its faces inside out; the box is
    // symmetric, so its z axis reversed is the same box.
    if (new Vector3().crossVectors(ax, ay).dot(az) < 0) az.negate();
  } else {
    t = capsuleShape();
    const a = new Vector3().fromArray(shape.a_mm);
    const b = new Vector3().fromArray(shape.b_mm);
    c.addVectors(a, b).multiplyScalar(0.5);
    const axis = b.sub(a);
    const length = axis.length();
    ay.copy(length > 1e-9 ? axis.divideScalar(length) : new Vector3(0, 1, 0));
    // Any two axes square to it and to each other, right-handed: a capsule is round about its axis.
    ax.set(1, 0, 0).applyQuaternion(new Quaternion().setFromUnitVectors(new Vector3(0, 1, 0), ay));
    az.crossVectors(ax, ay);
    round = shape.radius_mm;
    size.set(0, length / 2, 0);
  }
  const { corner, normal } = t;
  for (let v = 0; v < t.vertices; v++) {
    const k = v * 3;
    const nx = normal[k]!;
    const ny = normal[k + 1]!;
    const nz = normal[k + 2]!;
    const lx = corner[k]! * size.x + nx * round;
    const ly = corner[k + 1]! * size.y + ny * round;
    const lz = corner[k + 2]! * size.z + nz * round;
    const o = (at + v) * 3;
    out.position[o] = c.x + ax.x * lx + ay.x * ly + az.x * lz;
    out.position[o + 1] = c.y + ax.y * lx + ay.y * ly + az.y * lz;
    out.position[o + 2] = c.z + ax.z * lx + ay.z * ly + az.z * lz;
    out.normal[o] = ax.x * nx + ay.x * ny + az.x * nz;
    out.normal[o + 1] = ax.y * nx + ay.y * ny + az.y * nz;
    out.normal[o + 2] = ax.z * nx + ay.z * ny + az.z * nz;
  }
  for (let i = 0; i < t.index.length; i++) out.index[indexAt + i] = at + t.index[i]!;
}

/** The pieces' meshes as one geometry (the spine is static: one draw call per material). */
export function piecesGeometry(shapes: readonly BoneShape[]): BufferGeometry {
  let vertices = 0;
  let indices = 0;
  for (const s of shapes) {
    const n = pieceSize(s);
    vertices += n.vertices;
    indices += n.indices;
  }
  const out = { position: new Float32Array(vertices * 3), normal: new Float32Array(vertices * 3), index: new Uint32Array(indices) };
  let at = 0;
  let indexAt = 0;
  for (const s of shapes) {
    writePiece(s, out, at, indexAt);
    const n = pieceSize(s);
    at += n.vertices;
    indexAt += n.indices;
  }
  const g = new BufferGeometry();
  g.setAttribute("position", new BufferAttribute(out.position, 3));
  g.setAttribute("normal", new BufferAttribute(out.normal, 3));
  g.setIndex(new BufferAttribute(out.index, 1));
  return g;
}

/** A piece's geometry in the patient frame (`piecesGeometry` of one piece). */
export function pieceGeometry(shape: BoneShape): BufferGeometry {
  return piecesGeometry([shape]);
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
    this.labels.name = "vertebra labels";
    this.object.add(this.labels);
  }

  rebuild(_p: PatientView | null, spans: readonly LayerSpan[], spine: SpineGeometry): void {
    this.clear();
    if (spine.bones.length) this.fromBones(spine);
    else {
      this.procedural(spans, spine);
      this.merge();
    }
  }

  /** What the spine is built of now, for the browser tests (through the view's `built`). */
  get built(): SpineBuilt {
    return { ...this.stats };
  }

  /** The model's pieces, each where the model has it: written straight into one mesh per material. */
  private fromBones(spine: SpineGeometry): void {
    const marked = markedVertebrae(spine);
    const byMaterial: Array<[Material, BoneShape[]]> = [
      [this.bone, []],
      [this.marked, []],
      [this.disc, discBoxes(spine.bones)],
    ];
    for (const piece of spine.bones) byMaterial[marked.has(piece.vertebra) ? 1 : 0]![1].push(piece.shape);
    let meshes = 0;
    for (const [material, shapes] of byMaterial) {
      if (!shapes.length) continue;
      const g = piecesGeometry(shapes);
      this.owned.push(g);
      this.object.add(new Mesh(g, material));
      meshes++;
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
    this.stats = { source: "bones", pieces: spine.bones.length, meshes, labels: labelled };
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
