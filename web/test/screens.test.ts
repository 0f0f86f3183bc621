import { afterEach, describe, expect, it, vi } from "vitest";
import { TRANSITIONS, Screens, canGo, onTrainer, type Screen } from "../src/screens";

const ALL = Object.keys(TRANSITIONS) as Screen[];

/** A machine that records what it showed instead of touching a page. */
function recorded(): { screens: Screens; shown: Array<[Screen, Screen]> } {
  const shown: Array<[Screen, Screen]> = [];
  return { screens: new Screens((to, from) => shown.push([to, from])), shown };
}

describe("the screens", () => {
  afterEach(() => vi.restoreAllMocks());

  it("start at the page's own (the set-up's form, before a route picks)", () => {
    expect(recorded().screens.current).toBe("boot");
  });

  it("go through an attempt and back: set-up, trainer, summary, set-up, another attempt", () => {
    const { screens, shown } = recorded();
    for (const s of ["setup", "trainer", "summary", "setup", "trainer", "trainer", "summary", "summary", "trainer"] as const) expect(screens.go(s)).toBe(true);
    expect(screens.current).toBe("trainer");
    expect(shown.slice(0, 4)).toEqual([
      ["setup", "boot"],
      ["trainer", "setup"],
      ["summary", "trainer"],
      ["setup", "summary"],
    ]);
  });

  it("go to a review page or the player through the blank while the route's code loads", () => {
    for (const end of ["review", "player"] as const) {
      const { screens, shown } = recorded();
      expect(screens.go("blank")).toBe(true);
      expect(screens.go(end)).toBe(true);
      expect(shown).toEqual([
        ["blank", "boot"],
        [end, "blank"],
      ]);
    }
  });

  it("refuse a move the table does not allow, show nothing and stay where they were", () => {
    const warn = vi.spyOn(console, "warn").mockImplementation(() => {});
    const { screens, shown } = recorded();
    expect(screens.go("summary")).toBe(false); // boot: no attempt has run
    expect(screens.go("trainer")).toBe(false);
    expect(screens.current).toBe("boot");
    screens.go("setup");
    expect(screens.go("summary")).toBe(false); // the set-up has no attempt to sum up
    expect(screens.go("player")).toBe(false); // the live page never plays a recording
    expect(screens.go("setup")).toBe(false);
    expect(screens.current).toBe("setup");
    screens.go("trainer");
    expect(screens.go("setup")).toBe(false); // the way back is through the summary
    expect(screens.current).toBe("trainer");
    expect(shown).toEqual([
      ["setup", "boot"],
      ["trainer", "setup"],
    ]);
    expect(warn).toHaveBeenCalledTimes(6);
    expect(warn.mock.calls[0]?.[0]).toBe("screens: boot cannot go to summary");
  });

  it("never leave a review page or the player, nor go back to the page's own", () => {
    for (const from of ALL) expect(canGo(from, "boot")).toBe(false);
    for (const to of ALL) {
      expect(canGo("review", to)).toBe(false);
      expect(canGo("player", to)).toBe(false);
    }
  });

  it("name only screens they know", () => {
    for (const from of ALL) for (const to of TRANSITIONS[from]) expect(ALL).toContain(to);
  });

  it("count the summary as the trainer's screen (it draws and takes keys beneath it)", () => {
    expect(ALL.filter(onTrainer)).toEqual(["trainer", "summary"]);
  });
});
