import { describe, expect, it } from "vitest";
import { CapsuleGeometry, Matrix4, Quaternion, Vector3, type BufferGeometry } from "three";
import { RoundedBoxGeometry } from "three/examples/jsm/geometries/RoundedBoxGeometry.js";
import type { BonePiece, BoneShape } from "../src/bones";
import { boxRoundMm, discBoxes, pieceGeometry, piecesGeometry } from "../src/scene/spine";

const box = (centre: [number, number, number], axes: BonePiece["shape"] & { kind: "box" } extends { axes: infer A } ? A : never, half: [number, number, number]) =>
  ({ kind: "box", centre_mm: centre, axes, half_extents_mm: half }) as const;

/** Each vertex of a geometry in a piece's own axes, relative to its centre. */
function local(g: ReturnType<typeof pieceGeometry>, centre: readonly number[], axes: readonly (readonly number[])[]): Vector3[] {
  const p = g.getAttribute("position");
  const out: Vector3[] = [];
  for (let i = 0; i < p.count; i++) {
    const d = new Vector3(p.getX(i) - centre[0]!, p.getY(i) - centre[1]!, p.getZ(i) - centre[2]!);
    out.push(new Vector3(...axes.map((a) => d.x * a[0]! + d.y * a[1]! + d.z * a[2]!)));
  }
  return out;
}

describe("the bone pieces' geometry", () => {
  it("gives a box its extents, centre and axes (the rounding stays inside)", () => {
    const c = Math.cos(0.2);
    const s = Math.sin(0.2);
    // A spinous process leaning 0.2 rad cephalad, 8 x 22 x 26 mm, at the L3 level.
    const axes: [[number, number, number], [number, number, number], [number, number, number]] = [[1, 0, 0], [0, c, s], [0, -s, c]];
    const shape = box([0, 20, -26], axes, [4, 11, 13]);
    const g = pieceGeometry(shape);
    const pts = local(g, shape.centre_mm, axes);
    for (const [k, h] of [["x", 4], ["y", 11], ["z", 13]] as const) {
      expect(Math.max(...pts.map((p) => p[k]))).toBeCloseTo(h, 5);
      expect(Math.min(...pts.map((p) => p[k]))).toBeCloseTo(-h, 5);
    }
    // Rounded: no vertex at a corner.
    expect(pts.some((p) => Math.abs(p.x) > 3.999 && Math.abs(p.y) > 10.999 && Math.abs(p.z) > 12.999)).toBe(false);
    g.dispose();
  });

  it("keeps a box with left-handed axes the same box, faces out", () => {
    const axes: [[number, number, number], [number, number, number], [number, number, number]] = [[1, 0, 0], [0, 1, 0], [0, 0, -1]];
    const g = pieceGeometry(box([5, 0, -40], axes, [10, 4, 2]));
    g.computeBoundingBox();
    expect(g.boundingBox!.min.toArray()).toEqual([-5, -4, -42].map((v) => expect.closeTo(v, 5)));
    expect(g.boundingBox!.max.toArray()).toEqual([15, 4, -38].map((v) => expect.closeTo(v, 5)));
    // The normal of the vertex furthest out of the back points out of the back.
    const p = g.getAttribute("position");
    const n = g.getAttribute("normal");
    let top = 0;
    for (let i = 1; i < p.count; i++) if (p.getZ(i) > p.getZ(top)) top = i;
    expect(n.getZ(top)).toBeGreaterThan(0.5);
    g.dispose();
  });

  it("lays a capsule along its segment", () => {
    const g = pieceGeometry({ kind: "capsule", a_mm: [20, 5, -50], b_mm: [40, 5, -50], radius_mm: 4 });
    g.computeBoundingBox();
    expect(g.boundingBox!.min.toArray()).toEqual([16, 1, -54].map((v) => expect.closeTo(v, 5)));
    expect(g.boundingBox!.max.toArray()).toEqual([44, 9, -46].map((v) => expect.closeTo(v, 5)));
    g.dispose();
  });

  it("is three's rounded box and capsule, vertex for vertex, without a geometry per piece", () => {
    /** Each vertex (position and normal, rounded to 1e-4) of a geometry, as a sorted list. */
    const vertices = (g: BufferGeometry) => {
      const p = g.getAttribute("position");
      const n = g.getAttribute("normal");
      const key = (a: typeof p, i: number) => [a.getX(i), a.getY(i), a.getZ(i)].map((v) => (Math.round(v * 1e4) / 1e4 + 0).toFixed(4)).join(",");
      return [...new Set(Array.from({ length: p.count }, (_, i) => `${key(p, i)}|${key(n, i)}`))].sort();
    };
    const c = Math.cos(0.3);
    const s = Math.sin(0.3);
    const axes: [[number, number, number], [number, number, number], [number, number, number]] = [[c, s, 0], [-s, c, 0], [0, 0, 1]];
    const shape = box([3, -20, -40], axes, [6, 10, 2.5]);
    const ours = pieceGeometry(shape);
    const theirs = new RoundedBoxGeometry(12, 20, 5, 2, boxRoundMm(shape.half_extents_mm));
    theirs.applyMatrix4(new Matrix4().makeBasis(...(axes.map((a) => new Vector3(...a)) as [Vector3, Vector3, Vector3])).setPosition(3, -20, -40));
    expect(vertices(ours)).toEqual(vertices(theirs));
    // Indexed: a quarter of RoundedBoxGeometry's vertices, the same triangles.
    expect(ours.getAttribute("position").count * 4).toBeLessThanOrEqual(theirs.getAttribute("position").count);
    expect(ours.index!.count).toBe(theirs.getAttribute("position").count);
    const cap: BoneShape = { kind: "capsule", a_mm: [20, 5, -50], b_mm: [30, 12, -45], radius_mm: 4 };
    const axis = new Vector3(10, 7, 5);
    const three = new CapsuleGeometry(4, axis.length(), 4, 16);
    three.applyMatrix4(new Matrix4().compose(new Vector3(25, 8.5, -47.5), new Quaternion().setFromUnitVectors(new Vector3(0, 1, 0), axis.normalize()), new Vector3(1, 1, 1)));
    expect(vertices(pieceGeometry(cap))).toEqual(vertices(three));
    // Several pieces: one geometry, each piece's vertices where its own would be.
    const both = piecesGeometry([shape, cap]);
    expect(both.getAttribute("position").count).toBe(ours.getAttribute("position").count + pieceGeometry(cap).getAttribute("position").count);
    expect(Math.max(...both.index!.array)).toBe(both.getAttribute("position").count - 1);
  });

  it("puts a disc in each gap between the bodies, the sacrum's body the last", () => {
    const I: [[number, number, number], [number, number, number], [number, number, number]] = [[1, 0, 0], [0, 1, 0], [0, 0, 1]];
    const piece = (vertebra: string, bone: BonePiece["bone"], centre: [number, number, number], half: [number, number, number]): BonePiece => ({ bone, vertebra, shape: box(centre, I, half) });
    const bones = [
      piece("L4", "vertebral_body", [0, -20, -80], [25, 13, 17]),
      piece("L5", "vertebral_body", [0, -56, -80], [26, 13, 17]),
      piece("S1", "sacrum", [0, -95, -50], [30, 14, 10]), // its lamina
      piece("S1", "sacrum", [0, -90, -80], [24, 10, 17]), // its body
    ];
    const discs = discBoxes(bones);
    expect(discs).toHaveLength(2);
    // L4's lower face at y = -33, L5's upper at -43: a 10 mm disc at -38.
    expect(discs[0]!.centre_mm).toEqual([0, -38, -80]);
    expect(discs[0]!.half_extents_mm).toEqual([25 * 0.97, 5, 17 * 0.97].map((v) => expect.closeTo(v, 12)));
    // L5's lower face at -69, S1's body's upper at -80.
    expect(discs[1]!.centre_mm).toEqual([0, -74.5, -80]);
    expect(discs[1]!.half_extents_mm[1]).toBeCloseTo(5.5, 12);
  });
});
