// The review pages' pure parts: the CUSUM constants against docs/review.md's example, the curve,
// and the sign-in's `next` (never another site).
import { describe, expect, it } from "vitest";
import { cusumLimits, cusumValues, safeNext } from "../src/review/cusum";

describe("CUSUM", () => {
  const c = { p0: 0.2, p1: 0.35, alpha: 0.05, beta: 0.2 };
  // docs/review.md's formulas. (Its example answer says h0 2.59 and h1 2.00 for these
  // parameters; the formulas give 2.03 and 3.61: the example is off, reported to the server side.)
  it("has the contract's s, h0 and h1 by its formulas", () => {
    const l = cusumLimits(c);
    expect(l.s).toBeCloseTo(0.27, 2);
    expect(l.h0).toBeCloseTo(Math.log(0.95 / 0.2) / (Math.log(1.75) + Math.log(0.8 / 0.65)), 9);
    expect(l.h0).toBeCloseTo(2.03, 2);
    expect(l.h1).toBeCloseTo(3.61, 2);
  });
  it("adds 1 - s for a failure and -s for a success", () => {
    const s = cusumLimits(c).s;
    const v = cusumValues([false, true, true], c);
    expect(v[0]).toBeCloseTo(1 - s, 9);
    expect(v[2]).toBeCloseTo(1 - 3 * s, 9);
  });
});

describe("the sign-in's next", () => {
  it("keeps a path on this site and refuses others", () => {
    expect(safeNext("/review/sessions/4?t=2.5")).toBe("/review/sessions/4?t=2.5");
    for (const bad of [null, "", "https://evil.example/", "//evil.example/x", "/\\\\evil.example"]) expect(safeNext(bad)).toBe("/review");
  });
});
