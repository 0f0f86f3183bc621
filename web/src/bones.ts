//! The spine's bone as the model feels it (the session's `anatomy.bones`: boxes and capsules in
//! the patient frame, mm) and its sections by a plane, which the cross-section draws: a box's is
//! the polygon where the plane crosses its 12 edges, a capsule's the outline of the discs its
//! ball leaves on the plane. The section plane is the needle's: it holds the track's axis and the
//! patient's head-to-feet axis. Pure arithmetic: no DOM, no three.js.

import type { Anatomy } from "./net/protocol";

export type BonePiece = Anatomy["bones"][number];
export type BoneShape = BonePiece["shape"];
export type Vec3 = readonly [number, number, number];
/** A point in a section plane's own coordinates, mm. */
export type Point2 = [number, number];

/** A plane with two unit axes in it: a point's section coordinates are (p - origin) . u and . v. */
export interface SectionPlane {
  origin: Vec3;
  /** Its unit normal (u x v). */
  normal: Vec3;
  u: Vec3;
  v: Vec3;
}

const dot = (a: Vec3, b: Vec3) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
const sub = (a: Vec3, b: Vec3): Vec3 => [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
const add = (a: Vec3, b: Vec3, k = 1): Vec3 => [a[0] + b[0] * k, a[1] + b[1] * k, a[2] + b[2] * k];
const cross = (a: Vec3, b: Vec3): Vec3 => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
const unit = (a: Vec3): Vec3 => {
  const n = Math.hypot(a[0], a[1], a[2]);
  return [a[0] / n, a[1] / n, a[2] / n];
};

/** A plane through `origin` with unit axes `u` and `v` (made orthonormal, v adjusted). */
export function planeOf(origin: Vec3, u: Vec3, v: Vec3): SectionPlane {
  const uu = unit(u);
  const vv = unit(add(v, uu, -dot(v, uu)));
  return { origin, normal: cross(uu, vv), u: uu, v: vv };
}

/**
 * The needle's section plane for a track entering at `entry` along `dir` (hub to tip): it holds
 * the axis and the head-to-feet axis y. Its u is y and its v is the in-plane direction out of the
 * back (positive z), and its origin is where it meets the line y = z = 0, so that for a needle in
 * the midline the section's coordinates are the patient's (y, z). A track along y itself (never
 * one through the skin) gets the midline's plane through `entry`.
 */
export function needlePlane(entry: Vec3, dir: Vec3): SectionPlane {
  const n0 = cross(dir, [0, 1, 0]); // (-dz, 0, dx)
  const len = Math.hypot(n0[0], n0[2]);
  const n: Vec3 = len > 1e-9 ? [n0[0] / len, 0, n0[2] / len] : [1, 0, 0];
  // v: perpendicular to y and to n, pointing out of the back.
  let v: Vec3 = [-n[2], 0, n[0]];
  if (v[2] < 0) v = [-v[0], 0, -v[2]];
  // Where the plane meets y = z = 0: n . ((x, 0, 0) - entry) = 0.
  const x = Math.abs(n[0]) > 1e-6 ? entry[0] + (n[2] * entry[2]) / n[0] : entry[0];
  const origin: Vec3 = Math.abs(n[0]) > 1e-6 ? [x, 0, 0] : [entry[0], 0, entry[2]];
  return { origin, normal: cross([0, 1, 0], v), u: [0, 1, 0], v };
}

/** A point's section coordinates. */
export function toPlane(pl: SectionPlane, p: Vec3): Point2 {
  const d = sub(p, pl.origin);
  return [dot(d, pl.u), dot(d, pl.v)];
}

/** The box's 8 corners (patient frame). */
export function boxCorners(shape: Extract<BoneShape, { kind: "box" }>): Vec3[] {
  const [ax, ay, az] = shape.axes;
  const [hx, hy, hz] = shape.half_extents_mm;
  const out: Vec3[] = [];
  for (const sx of [-1, 1]) for (const sy of [-1, 1]) for (const sz of [-1, 1]) out.push(add(add(add(shape.centre_mm, ax, sx * hx), ay, sy * hy), az, sz * hz));
  return out;
}

/** The box's 12 edges, as pairs of indices into `boxCorners` (which differ in one sign). */
const EDGES: ReadonlyArray<readonly [number, number]> = (() => {
  const e: Array<[number, number]> = [];
  for (let i = 0; i < 8; i++) for (const bit of [1, 2, 4]) if (!(i & bit)) e.push([i, i | bit]);
  return e;
})();

/** Points in convex position ordered anticlockwise around their centroid, near-duplicates dropped. */
function convexOrder(pts: Point2[]): Point2[] {
  const uniq: Point2[] = [];
  for (const p of pts) if (!uniq.some((q) => Math.abs(q[0] - p[0]) < 1e-7 && Math.abs(q[1] - p[1]) < 1e-7)) uniq.push(p);
  if (uniq.length < 3) return [];
  const cx = uniq.reduce((s, p) => s + p[0], 0) / uniq.length;
  const cy = uniq.reduce((s, p) => s + p[1], 0) / uniq.length;
  return uniq.sort((a, b) => Math.atan2(a[1] - cy, a[0] - cx) - Math.atan2(b[1] - cy, b[0] - cx));
}

/**
 * A box's section by a plane: the convex polygon (anticlockwise in u, v) of the points where its
 * edges cross the plane; empty when the plane misses it or only touches an edge or a corner.
 */
export function boxSection(shape: Extract<BoneShape, { kind: "box" }>, pl: SectionPlane): Point2[] {
  const c = boxCorners(shape);
  const d = c.map((p) => dot(sub(p, pl.origin), pl.normal));
  const pts: Point2[] = [];
  for (let i = 0; i < 8; i++) if (d[i] === 0) pts.push(toPlane(pl, c[i]!));
  for (const [i, j] of EDGES) {
    const di = d[i]!;
    const dj = d[j]!;
    if ((di < 0 && dj > 0) || (di > 0 && dj < 0)) pts.push(toPlane(pl, add(c[i]!, sub(c[j]!, c[i]!), di / (di - dj))));
  }
  return convexOrder(pts);
}

/** The andrew monotone chain: the convex hull of points, anticlockwise. */
function hull(pts: Point2[]): Point2[] {
  const p = [...pts].sort((a, b) => a[0] - b[0] || a[1] - b[1]);
  if (p.length < 3) return p;
  const turn = (o: Point2, a: Point2, b: Point2) => (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]);
  const lower: Point2[] = [];
  for (const q of p) {
    while (lower.length >= 2 && turn(lower[lower.length - 2]!, lower[lower.length - 1]!, q) <= 0) lower.pop();
    lower.push(q);
  }
  const upper: Point2[] = [];
  for (let i = p.length - 1; i >= 0; i--) {
    const q = p[i]!;
    while (upper.length >= 2 && turn(upper[upper.length - 2]!, upper[upper.length - 1]!, q) <= 0) upper.pop();
    upper.push(q);
  }
  return lower.slice(0, -1).concat(upper.slice(0, -1));
}

/** Segments along a capsule's axis, and points around each disc, that `capsuleSection` samples. */
const CAPSULE_STEPS = 16;
const CIRCLE_POINTS = 24;

/**
 * A capsule's section by a plane: the set of the plane's points within the radius of its axis
 * segment, which is convex (a capsule and a plane are). Each point of the axis within the radius
 * of the plane leaves a disc on it (centred at the point's projection, of radius
 * sqrt(r^2 - d^2)); the outline is the hull of those discs, sampled at CAPSULE_STEPS + 1 points
 * of the axis and CIRCLE_POINTS around each: within 0.1 mm of the exact outline for the spine's
 * radii (a few mm) and lengths (the tests measure it). Empty when the plane misses it.
 */
export function capsuleSection(shape: Extract<BoneShape, { kind: "capsule" }>, pl: SectionPlane): Point2[] {
  const { a_mm: a, b_mm: b, radius_mm: r } = shape;
  const da = dot(sub(a, pl.origin), pl.normal);
  const db = dot(sub(b, pl.origin), pl.normal);
  // The stretch of the axis (t in 0..1) within r of the plane: |da + (db - da) t| <= r.
  let t0 = 0;
  let t1 = 1;
  const k = db - da;
  if (Math.abs(k) < 1e-12) {
    if (Math.abs(da) >= r) return [];
  } else {
    const ta = (-r - da) / k;
    const tb = (r - da) / k;
    t0 = Math.max(0, Math.min(ta, tb));
    t1 = Math.min(1, Math.max(ta, tb));
    if (t1 <= t0) return [];
  }
  const pts: Point2[] = [];
  for (let i = 0; i <= CAPSULE_STEPS; i++) {
    const t = t0 + ((t1 - t0) * i) / CAPSULE_STEPS;
    const d = da + k * t;
    const rho = Math.sqrt(Math.max(0, r * r - d * d));
    const [cu, cv] = toPlane(pl, add(a, sub(b, a), t));
    if (rho < 1e-9) {
      pts.push([cu, cv]); // where the axis leaves the band: the outline's tip
      continue;
    }
    for (let j = 0; j < CIRCLE_POINTS; j++) {
      const th = (2 * Math.PI * j) / CIRCLE_POINTS;
      pts.push([cu + rho * Math.cos(th), cv + rho * Math.sin(th)]);
    }
  }
  return pts.length >= 3 ? hull(pts) : [];
}

/** A piece's section by a plane (see `boxSection`, `capsuleSection`). */
export function pieceSection(shape: BoneShape, pl: SectionPlane): Point2[] {
  return shape.kind === "box" ? boxSection(shape, pl) : capsuleSection(shape, pl);
}

/** A piece's highest point out of the back (largest z), patient frame: where a label goes. */
export function pieceTop(shape: BoneShape): Vec3 {
  if (shape.kind === "capsule") {
    const top = shape.a_mm[2] >= shape.b_mm[2] ? shape.a_mm : shape.b_mm;
    return [top[0], top[1], top[2] + shape.radius_mm];
  }
  return boxCorners(shape).reduce((best, p) => (p[2] > best[2] ? p : best));
}

/** The area of a polygon (shoelace; positive anticlockwise), mm^2. */
export function polygonArea(pts: readonly Point2[]): number {
  let s = 0;
  for (let i = 0; i < pts.length; i++) {
    const p = pts[i]!;
    const q = pts[(i + 1) % pts.length]!;
    s += p[0] * q[1] - q[0] * p[1];
  }
  return s / 2;
}
