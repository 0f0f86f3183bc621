// The rating form's logic (docs/review.md, "Ratings"): the draft from the checklist and the
// instructor's earlier rating, what it refuses before sending, the body it sends, and the lines
// the pages show.
import { describe, expect, it } from "vitest";
import type { Agreement, ChecklistItem, Rating } from "../src/net/api";
import { agreementLines, bySession, draftFrom, draftProblem, mineOf, percent, ratingBody, ratingLine } from "../src/review/rating";

const items: ChecklistItem[] = [
  { id: "reach_skin", step: "epidural_insertion", name: "Reach skin tissue" },
  { id: "puncture_fat", step: "epidural_insertion", name: "Puncture subcutaneous fat" },
  { id: "pass_flavum", step: "epidural_insertion", name: "Pass ligamentum flavum (LF)" },
];

const rating = (session_id: number, instructor_id: number, global: number, done: Record<string, boolean>, comment = ""): Rating => ({
  session_id,
  instructor_id,
  instructor: `i${instructor_id}`,
  checklist: Object.entries(done).map(([item, d]) => ({ item, done: d })),
  global,
  comment,
  created_at_s: 1,
  updated_at_s: 1,
});

describe("the rating form", () => {
  it("starts blank without an earlier rating and refuses to send without a global rating", () => {
    const d = draftFrom(items, null);
    expect([...d.done.values()]).toEqual([false, false, false]);
    expect(d.global).toBeNull();
    expect(draftProblem(d)).toBe("Choose a global rating from 1 to 5.");
  });

  it("fills from the instructor's own rating; an item it lacks starts not done", () => {
    const mine = rating(4, 7, 3, { reach_skin: true, pass_flavum: true }, "steady");
    const theirs = rating(4, 8, 5, { reach_skin: true });
    expect(mineOf([theirs, mine], 7)).toBe(mine);
    expect(mineOf([theirs], 7)).toBeNull();
    const d = draftFrom(items, mine);
    expect(Object.fromEntries(d.done)).toEqual({ reach_skin: true, puncture_fat: false, pass_flavum: true });
    expect(d.global).toBe(3);
    expect(d.comment).toBe("steady");
    expect(draftProblem(d)).toBeNull();
  });

  it("sends every item in the checklist's order, the global rating and the trimmed comment", () => {
    const d = draftFrom(items, null);
    d.done.set("pass_flavum", true);
    d.global = 4;
    d.comment = "  good loss of resistance  ";
    expect(ratingBody(items, d)).toEqual({
      checklist: [
        { item: "reach_skin", done: false },
        { item: "puncture_fat", done: false },
        { item: "pass_flavum", done: true },
      ],
      global: 4,
      comment: "good loss of resistance",
    });
  });

  it("refuses a comment over 2,000 characters (counted as characters, not UTF-16 units)", () => {
    const d = draftFrom(items, null);
    d.global = 2;
    d.comment = "é".repeat(2000);
    expect(draftProblem(d)).toBeNull();
    d.comment = "😀".repeat(2000); // two UTF-16 units each, one character
    expect(draftProblem(d)).toBeNull();
    d.comment = "x".repeat(2001);
    expect(draftProblem(d)).toBe("The comment has more than 2000 characters.");
    d.global = 6;
    expect(draftProblem(d)).toBe("The global rating is 1 to 5.");
  });
});

describe("ratings and agreement on the pages", () => {
  it("reads a rating in a line and groups ratings by attempt", () => {
    const a = rating(4, 7, 4, { reach_skin: true, puncture_fat: true, pass_flavum: false }, "steady");
    expect(ratingLine(a)).toBe("i7: 4/5, 2 of 3 steps done — steady");
    const grouped = bySession([a, rating(5, 7, 2, {}), rating(4, 8, 3, {})]);
    expect([...grouped.keys()]).toEqual([4, 5]);
    expect(grouped.get(4)!.map((r) => r.instructor_id)).toEqual([7, 8]);
  });

  it("says the agreement in words, with none yet and with a kappa that is undefined", () => {
    const a: Agreement = { cohort: "Year 1", n: 2, exact: 0.5, within_one: 1, kappa_quadratic: 2 / 3, items: [] };
    expect(agreementLines(a)).toEqual(["2 attempts rated by two instructors.", "Global rating: exact agreement 50%, within one point 100%, quadratic-weighted kappa 0.67."]);
    expect(agreementLines({ ...a, n: 1, kappa_quadratic: null })[1]).toContain("kappa undefined (every rating the same)");
    expect(agreementLines({ ...a, n: 0 })).toEqual(["No attempt of Year 1 has been rated by two instructors yet."]);
    expect(percent(null)).toBe("—");
    expect(percent(2 / 3)).toBe("67%");
  });
});
