import { describe, expect, it } from "vitest";
import { boxSection, capsuleSection, needlePlane, pieceTop, planeOf, polygonArea, toPlane, type BoneShape, type Point2, type SectionPlane, type Vec3 } from "../src/bones";

type Box = Extract<BoneShape, { kind: "box" }>;
type Capsule = Extract<BoneShape, { kind: "capsule" }>;

const cube: Box = { kind: "box", centre_mm: [0, 0, 0], axes: [[1, 0, 0], [0, 1, 0], [0, 0, 1]], half_extents_mm: [1, 1, 1] };
const sorted = (pts: Point2[]) => pts.map(([u, v]) => [Number(u.toFixed(9)) + 0, Number(v.toFixed(9)) + 0]).sort((a, b) => a[0]! - b[0]! || a[1]! - b[1]!);
const norm = (a: Vec3): Vec3 => {
  const n = Math.hypot(...a);
  return [a[0] / n, a[1] / n, a[2] / n];
};

describe("a box's section", () => {
  it("is the square across a cube's middle", () => {
    const pts = boxSection(cube, planeOf([0, 0, 0], [1, 0, 0], [0, 1, 0]));
    expect(sorted(pts)).toEqual([[-1, -1], [-1, 1], [1, -1], [1, 1]]);
    expect(polygonArea(pts)).toBeCloseTo(4, 12); // anticlockwise
  });

  it("is the regular hexagon of side sqrt(2) where the plane normal to a diagonal cuts the cube's centre", () => {
    const n = norm([1, 1, 1]);
    const u = norm([1, -1, 0]);
    const v: Vec3 = [n[1] * u[2] - n[2] * u[1], n[2] * u[0] - n[0] * u[2], n[0] * u[1] - n[1] * u[0]];
    const pts = boxSection(cube, planeOf([0, 0, 0], u, v));
    expect(pts).toHaveLength(6);
    for (let i = 0; i < 6; i++) {
      const p = pts[i]!;
      const q = pts[(i + 1) % 6]!;
      expect(Math.hypot(p[0] - q[0], p[1] - q[1])).toBeCloseTo(Math.SQRT2, 12);
      expect(Math.hypot(p[0], p[1])).toBeCloseTo(Math.SQRT2, 12);
    }
    expect(polygonArea(pts)).toBeCloseTo(3 * Math.sqrt(3), 12); // (3 sqrt 3 / 2) s^2, s^2 = 2
  });

  it("is the triangle (1,1,0), (1,0,1), (0,1,1) where the plane x + y + z = 2 cuts a corner off", () => {
    const n = norm([1, 1, 1]);
    const u = norm([1, -1, 0]);
    const v: Vec3 = [n[1] * u[2] - n[2] * u[1], n[2] * u[0] - n[0] * u[2], n[0] * u[1] - n[1] * u[0]];
    const pl = planeOf([2 / 3, 2 / 3, 2 / 3], u, v);
    const pts = boxSection(cube, pl);
    expect(sorted(pts)).toEqual(sorted([toPlane(pl, [1, 1, 0]), toPlane(pl, [1, 0, 1]), toPlane(pl, [0, 1, 1])]));
    expect(polygonArea(pts)).toBeCloseTo(Math.sqrt(3) / 2, 12);
  });

  it("turns with the box: a lamina-like slab rotated 30 degrees about y, cut by the plane x = 0", () => {
    // 40 x 20 x 6 mm, centre (10, 5, -40), its x axis 30 degrees down (towards -z) from the patient's x.
    const c = Math.cos(Math.PI / 6);
    const s = Math.sin(Math.PI / 6);
    const slab: Box = { kind: "box", centre_mm: [10, 5, -40], axes: [[c, 0, -s], [0, 1, 0], [s, 0, c]], half_extents_mm: [20, 10, 3] };
    const pts = boxSection(slab, needlePlane([0, 0, 0], [0, 0, -1]));
    // The plane x = 0 crosses the slab's local x at -10/c +- 3 tan 30 (front and back faces),
    // a parallelogram 20 mm along y whose z is -40 + 10 tan 30 -+ 3 / c.
    const zs = pts.map((p) => p[1]);
    expect(pts).toHaveLength(4);
    expect(Math.min(...pts.map((p) => p[0]))).toBeCloseTo(-5, 12);
    expect(Math.max(...pts.map((p) => p[0]))).toBeCloseTo(15, 12);
    expect(Math.max(...zs)).toBeCloseTo(-40 + 10 * Math.tan(Math.PI / 6) + 3 / c, 9);
    expect(Math.min(...zs)).toBeCloseTo(-40 + 10 * Math.tan(Math.PI / 6) - 3 / c, 9);
    expect(polygonArea(pts)).toBeCloseTo(20 * (6 / c), 9);
  });

  it("is empty when the plane misses the box or only touches its edge", () => {
    expect(boxSection(cube, planeOf([0, 0, 2], [1, 0, 0], [0, 1, 0]))).toEqual([]);
    const n = norm([1, 1, 0]);
    expect(boxSection(cube, planeOf([1, 1, 0], [0, 0, 1], [n[1], -n[0], 0]))).toEqual([]);
  });
});

describe("a capsule's section", () => {
  const rod: Capsule = { kind: "capsule", a_mm: [-10, 0, 0], b_mm: [10, 0, 0], radius_mm: 5 };

  it("is the stadium 30 x 10 mm where the plane holds its axis", () => {
    const pts = capsuleSection(rod, planeOf([0, 0, 0], [1, 0, 0], [0, 1, 0]));
    expect(Math.min(...pts.map((p) => p[0]))).toBeCloseTo(-15, 9);
    expect(Math.max(...pts.map((p) => p[0]))).toBeCloseTo(15, 9);
    expect(Math.max(...pts.map((p) => p[1]))).toBeCloseTo(5, 9);
    // 20 x 10 plus a disc of radius 5; the sampled outline lies inside, within 0.5 %.
    const exact = 200 + Math.PI * 25;
    expect(polygonArea(pts)).toBeLessThanOrEqual(exact);
    expect(polygonArea(pts)).toBeGreaterThan(exact * 0.995);
  });

  it("is the narrower stadium of half width 4 mm 3 mm off its axis", () => {
    const pts = capsuleSection(rod, planeOf([0, 0, 3], [1, 0, 0], [0, 1, 0]));
    expect(Math.max(...pts.map((p) => p[0]))).toBeCloseTo(14, 9);
    expect(Math.max(...pts.map((p) => p[1]))).toBeCloseTo(4, 9);
    expect(polygonArea(pts)).toBeGreaterThan((160 + Math.PI * 16) * 0.995);
  });

  it("is the disc of its radius across the axis, and nothing past its ends", () => {
    const pts = capsuleSection(rod, planeOf([0, 0, 0], [0, 1, 0], [0, 0, 1]));
    for (const [u, v] of pts) expect(Math.hypot(u, v)).toBeCloseTo(5, 9);
    expect(polygonArea(pts)).toBeGreaterThan(Math.PI * (5 - 0.05) ** 2); // within 0.05 mm of the circle
    // Through the end's ball, 3 mm past the end: a disc of radius 4.
    const cap = capsuleSection(rod, planeOf([13, 0, 0], [0, 1, 0], [0, 0, 1]));
    for (const [u, v] of cap) expect(Math.hypot(u, v)).toBeCloseTo(4, 9);
    expect(capsuleSection(rod, planeOf([15.01, 0, 0], [0, 1, 0], [0, 0, 1]))).toEqual([]);
    expect(capsuleSection(rod, planeOf([0, 0, 5.01], [1, 0, 0], [0, 1, 0]))).toEqual([]);
  });

  it("follows the exact outline within 0.5 mm for an oblique cut", () => {
    // A transverse process like the spine's: 30 mm long, 4 mm radius, cut 25 degrees off its axis.
    const cap: Capsule = { kind: "capsule", a_mm: [15, 2, -50], b_mm: [45, -1, -52], radius_mm: 4 };
    const th = (25 * Math.PI) / 180;
    const pl = planeOf([30, 0.5, -51], [Math.cos(th), 0, Math.sin(th)], [0, 1, 0]);
    const pts = capsuleSection(cap, pl);
    expect(pts.length).toBeGreaterThan(10);
    // The exact section: the plane's points within 4 mm of the segment.
    const from = (u: number, v: number): Vec3 => [pl.origin[0] + pl.u[0] * u + pl.v[0] * v, pl.origin[1] + pl.u[1] * u + pl.v[1] * v, pl.origin[2] + pl.u[2] * u + pl.v[2] * v];
    const distToAxis = (p: Vec3) => {
      const ab = [cap.b_mm[0] - cap.a_mm[0], cap.b_mm[1] - cap.a_mm[1], cap.b_mm[2] - cap.a_mm[2]];
      const ap = [p[0] - cap.a_mm[0], p[1] - cap.a_mm[1], p[2] - cap.a_mm[2]];
      const t = Math.max(0, Math.min(1, (ab[0]! * ap[0]! + ab[1]! * ap[1]! + ab[2]! * ap[2]!) / (ab[0]! ** 2 + ab[1]! ** 2 + ab[2]! ** 2)));
      return Math.hypot(ap[0]! - ab[0]! * t, ap[1]! - ab[1]! * t, ap[2]! - ab[2]! * t);
    };
    // Every vertex is in the capsule (on its surface).
    for (const [u, v] of pts) expect(distToAxis(from(u, v))).toBeLessThan(4 + 1e-6);
    // Along 180 rays from a point inside, the exact boundary (by bisection) and the polygon's agree.
    const cu = pts.reduce((s, p) => s + p[0], 0) / pts.length;
    const cv = pts.reduce((s, p) => s + p[1], 0) / pts.length;
    expect(distToAxis(from(cu, cv))).toBeLessThan(4);
    const polyReach = (dx: number, dy: number) => {
      let best = Infinity;
      for (let i = 0; i < pts.length; i++) {
        const p = pts[i]!;
        const q = pts[(i + 1) % pts.length]!;
        // Solve c + s (dx, dy) = p + w (q - p).
        const ex = q[0] - p[0];
        const ey = q[1] - p[1];
        const det = dx * -ey - dy * -ex;
        if (Math.abs(det) < 1e-12) continue;
        const rx = p[0] - cu;
        const ry = p[1] - cv;
        const s = (rx * -ey - ry * -ex) / det;
        const w = (dx * ry - dy * rx) / det;
        if (s > 0 && w >= -1e-9 && w <= 1 + 1e-9) best = Math.min(best, s);
      }
      return best;
    };
    let worst = 0;
    for (let k = 0; k < 180; k++) {
      const a = (2 * Math.PI * k) / 180;
      const [dx, dy] = [Math.cos(a), Math.sin(a)];
      let lo = 0;
      let hi = 60;
      for (let i = 0; i < 60; i++) {
        const mid = (lo + hi) / 2;
        if (distToAxis(from(cu + dx * mid, cv + dy * mid)) <= 4) lo = mid;
        else hi = mid;
      }
      worst = Math.max(worst, Math.abs(lo - polyReach(dx, dy)));
    }
    expect(worst).toBeLessThan(0.5);
    expect(worst).toBeLessThan(0.1); // in fact
  });
});

describe("the needle's plane", () => {
  it("is the midline's (y, z) for a needle in the midline, whatever its cephalad tilt", () => {
    const pl: SectionPlane = needlePlane([0, 0, 0], norm([0, Math.tan(0.2), -1]));
    expect(toPlane(pl, [0, 12, -30])).toEqual([12, -30]);
    expect(toPlane(pl, [5, 12, -30])).toEqual([12, -30]); // seen along x
  });

  it("holds a needle angled 10 degrees to the left, entering 8 mm left of the midline", () => {
    const th = (10 * Math.PI) / 180;
    const dir: Vec3 = [Math.sin(th) * Math.cos(0.1), Math.sin(0.1), -Math.cos(th) * Math.cos(0.1)];
    const entry: Vec3 = [8, 3, 0];
    const pl = needlePlane(entry, dir);
    for (const t of [0, 20, 50]) {
      const p: Vec3 = [entry[0] + dir[0] * t, entry[1] + dir[1] * t, entry[2] + dir[2] * t];
      const d = (p[0] - pl.origin[0]) * pl.normal[0] + (p[1] - pl.origin[1]) * pl.normal[1] + (p[2] - pl.origin[2]) * pl.normal[2];
      expect(Math.abs(d)).toBeLessThan(1e-12);
      // In the plane the track keeps its length: depth t along it is t.
      const [u, v] = toPlane(pl, p);
      const [u0, v0] = toPlane(pl, entry);
      expect(Math.hypot(u - u0, v - v0)).toBeCloseTo(t, 12);
    }
    expect(pl.origin[1]).toBe(0);
    expect(pl.origin[2]).toBe(0);
    expect(toPlane(pl, entry)[1]).toBeCloseTo(0, 12);
  });
});

describe("a piece's top", () => {
  it("is the highest corner of a box and the top of a capsule's upper ball", () => {
    expect(pieceTop({ ...cube, centre_mm: [0, 10, -20] })[2]).toBe(-19);
    expect(pieceTop({ kind: "capsule", a_mm: [0, 0, -30], b_mm: [0, 0, -20], radius_mm: 3 })).toEqual([0, 0, -17]);
  });
});
