// The review pages' loads: an answer to an earlier question, arriving after a later one's, is
// not drawn.

import { describe, expect, it } from "vitest";
import { latestOnly } from "../src/review/latest";

describe("latestOnly", () => {
  it("keeps only the last load current, whatever order the answers come in", async () => {
    const begin = latestOnly();
    const drawn: string[] = [];
    const load = async (what: string, ms: number) => {
      const current = begin();
      await new Promise((r) => setTimeout(r, ms));
      if (current()) drawn.push(what);
    };
    // The week's board asked first and answered last; the all-time board asked after it.
    await Promise.all([load("week", 30), load("all", 5)]);
    expect(drawn).toEqual(["all"]);
    // A load alone is drawn.
    await load("again", 1);
    expect(drawn).toEqual(["all", "again"]);
  });
});
