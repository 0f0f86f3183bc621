//! The patient: a procedurally built torso (shaped by height and weight: an obese patient is wider
//! and rounder), a neck and head, with a skin material that dimples where the needle presses
//! (dimple.ts) and can be drawn see-through or cut open for the cross-section view.

import {
  BufferAttribute,
  BufferGeometry,
  Color,
  DoubleSide,
  FrontSide,
  Group,
  Mesh,
  MeshStandardMaterial,
  SphereGeometry,
  CylinderGeometry,
  type Plane,
} from "three";
import { backHeights, layerStyle, torsoShape, type BackSurface, type LayerSpan, type SpineGeometry } from "../anatomy";
import type { PatientView } from "../net/protocol";
import { dimpleUniforms, injectDimple, type DimpleUniforms } from "./dimple";
import type { Frame, SceneLayer } from "./layer";

/** t in [-1, 1] to [-1, 1], dense near 0: fine vertices where the needle meets the skin. */
const warp = (t: number, a: number) => a * t + (1 - a) * t * t * t;

/**
 * The torso's surface: a stack of superellipse rings along y whose backs lie in the plane z = 0,
 * raised where `back` says (the spinous processes and the iliac crests, `backHeightMm`: the
 * height palpation feels, added to each vertex of the back, `backWeight`).
 */
export function torsoGeometry(p: PatientView | null, nu = 140, nv = 120, back: BackSurface | null = null): BufferGeometry {
  const shape = p ? torsoShape(p) : { halfWidth_mm: 160, halfDepth_mm: 110, length_mm: 610 };
  const yBottom = -0.38 * shape.length_mm;
  const yTop = 0.62 * shape.length_mm;
  const pos = new Float32Array((nu + 1) * (nv + 1) * 3);
  const idx: number[] = [];
  const n = 2.6; // superellipse exponent: a flatter back and flanks than an ellipse
  const crests = !!back && back.crest_height_mm > 0;
  const height = backHeights(back);
  let crestRaise = 0;
  let k = 0;
  for (let j = 0; j <= nv; j++) {
    // y dense around the insertion site (y = 0).
    const tv = (j / nv) * 2 - 1;
    const y = tv < 0 ? -warp(-tv, 0.12) * -yBottom : warp(tv, 0.12) * yTop;
    const f = (y - yBottom) / (yTop - yBottom); // 0 bottom .. 1 top
    // Hips, waist, chest, shoulders; the ends round off.
    const widthProfile = 1.12 - 0.16 * Math.exp(-(((f - 0.42) / 0.16) ** 2)) + 0.14 * Math.exp(-(((f - 0.9) / 0.12) ** 2));
    const endRound = Math.sqrt(Math.max(0, 1 - ((f - 0.5) / 0.5) ** 8));
    const w = shape.halfWidth_mm * widthProfile * endRound;
    const d = shape.halfDepth_mm * (0.95 + 0.1 * Math.exp(-(((f - 0.35) / 0.2) ** 2))) * endRound;
    for (let i = 0; i <= nu; i++) {
      const tu = (i / nu) * 2 - 1;
      const th = Math.PI * warp(tu, 0.1);
      const s = Math.sin(th);
      const c = Math.cos(th);
      const x = w * Math.sign(s) * Math.abs(s) ** (2 / n);
      const z = -d + d * Math.sign(c) * Math.abs(c) ** (2 / n);
      const raise = backWeight(z) * height(x, y);
      if (crests && Math.hypot(Math.abs(x) - back.crest_x_mm, y - back.tuffier_y_mm) < CREST_NEAR_MM) crestRaise = Math.max(crestRaise, raise);
      pos[k++] = x;
      pos[k++] = y;
      pos[k++] = z + raise;
    }
  }
  for (let j = 0; j < nv; j++) {
    for (let i = 0; i < nu; i++) {
      const a = j * (nu + 1) + i;
      const b = a + nu + 1;
      idx.push(a, a + 1, b, b, a + 1, b + 1);
    }
  }
  const g = new BufferGeometry();
  g.setAttribute("position", new BufferAttribute(pos, 3));
  g.setIndex(idx);
  g.computeVertexNormals();
  const built: BackBuilt = { crests, crest_raise_mm: crestRaise };
  g.userData.back = built;
  return g;
}

/**
 * How much of the back's raise a vertex of the unraised torso at `z` takes: all of it within
 * 20 mm of the back's plane, none from 40 mm in (the flanks and the front), smoothly between, so
 * that the torso stays closed and smooth (the raise is `surface_z_mm`, which is not 0 away from
 * the bumps: minus their height at the origin, a few tenths of a millimetre).
 */
export function backWeight(z: number): number {
  const t = Math.min(1, Math.max(0, (z + 40) / 20));
  return t * t * (3 - 2 * t);
}

/** How near a crest's top a vertex counts in `BackBuilt.crest_raise_mm`, mm. */
const CREST_NEAR_MM = 10;

/** What the torso's back was built with, for the browser tests (through the view's `back`). */
export interface BackBuilt {
  /** Whether it was given the iliac crests. */
  crests: boolean;
  /** The most a vertex within 10 mm of a crest's top was raised, mm (0 without crests). */
  crest_raise_mm: number;
}

export class PatientLayer implements SceneLayer {
  readonly object = new Group();
  private torso: Mesh<BufferGeometry, MeshStandardMaterial>;
  private readonly head: Mesh;
  private readonly neck: Mesh;
  readonly dimple: DimpleUniforms = dimpleUniforms();
  private readonly skin: MeshStandardMaterial;

  /**
   * The torso's mesh resolution. On a software rasteriser (no GPU) the vertex work of the full
   * mesh (17k vertices, each through the dimple shader, drawn double-sided) is what holds the main
   * thread in the WebGL call: half the rings each way (about 1.4 mm apart at the site, still
   * several vertices across the dimple's 4 mm spread) doubled the frame rate in scripts/bench-web.
   */
  private readonly res: [number, number];

  constructor(
    /** The section's clipping planes (shared with the renderer's other layers; empty: no cut). */
    private readonly clip: Plane[],
    software = false,
  ) {
    this.res = software ? [70, 60] : [140, 120];
    this.skin = new MeshStandardMaterial({
      color: new Color(0xe0ac8f),
      roughness: 0.62,
      metalness: 0,
      side: DoubleSide,
      clippingPlanes: clip,
    });
    injectDimple(this.skin, this.dimple);
    // Built by the first rebuild (the renderer's owner sends one before its first draw): a torso
    // built here would be thrown away unseen.
    this.torso = new Mesh(new BufferGeometry(), this.skin);
    this.torso.renderOrder = 10;
    this.head = new Mesh(new SphereGeometry(95, 32, 24), this.skin);
    this.neck = new Mesh(new CylinderGeometry(50, 58, 110, 24), this.skin);
    this.object.add(this.torso, this.head, this.neck);
    this.place(null);
  }

  private place(p: PatientView | null): void {
    const shape = p ? torsoShape(p) : { halfDepth_mm: 110, length_mm: 610, halfWidth_mm: 160 };
    const top = 0.62 * shape.length_mm;
    this.neck.position.set(0, top + 30, -shape.halfDepth_mm * 1.05);
    this.head.position.set(0, top + 150, -shape.halfDepth_mm * 1.15);
  }

  /** What the back was last built with. */
  /** Whether the skin is drawn see-through (the browser tests read it through the view's `shown`). */
  get seeThrough(): boolean {
    return this.skin.transparent;
  }

  get built(): BackBuilt {
    return { ...((this.torso.geometry.userData.back as BackBuilt | undefined) ?? { crests: false, crest_raise_mm: 0 }) };
  }

  rebuild(p: PatientView | null, _spans: readonly LayerSpan[], spine: SpineGeometry): void {
    this.torso.geometry.dispose();
    this.torso.geometry = torsoGeometry(p, ...this.res, spine.back);
    this.place(p);
  }

  update(f: Frame): void {
    const see = f.aids.seeThrough;
    // See-through and uncut, only the skin's outside is drawn: three.js draws a transparent
    // double-sided mesh twice (its inside, then its outside), and on a software rasteriser that
    // second torso was a third of each frame's raster (scripts/bench-playback: the GPU's task per
    // frame 142 ms at the median, 88 with the outside alone). Opaque or cut open, both sides.
    const side = see && this.clip.length === 0 ? FrontSide : DoubleSide;
    if (this.skin.transparent !== see || this.skin.side !== side) {
      this.skin.transparent = see;
      this.skin.side = side;
      this.skin.depthWrite = !see;
      this.skin.needsUpdate = true;
    }
    this.skin.opacity = see ? 0.4 : 1;
    // The dimple: while the skin is pressed but not yet punctured.
    const s = f.sample;
    const pressing = !!s && s.in_tissue && s.layer === "skin" && s.stage === "pre" && s.depth_mm > 0;
    const u = this.dimple;
    if (pressing && s) {
      const entry = f.track?.entry ?? [s.tip_mm[0], s.tip_mm[1], 0];
      u.uDimpleContact.value.set(entry[0], entry[1], entry[2]);
      u.uDimpleDir.value.set(s.direction[0], s.direction[1], s.direction[2]);
      u.uDimplePress.value = s.depth_mm;
      u.uDimpleStiffness.value = layerStyle("skin").stiffness;
    } else {
      u.uDimplePress.value = 0;
    }
  }

  dispose(): void {
    this.torso.geometry.dispose();
    this.head.geometry.dispose();
    this.neck.geometry.dispose();
    this.skin.dispose();
  }
}
