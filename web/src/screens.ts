//! Which screen the page shows, and the one place that switches it: the set-up, the live trainer,
//! the summary over it, the review pages and the player (the trainer's screen, in its playback
//! mode). `Screens.go` refuses a move the table does not allow and leaves the screen as it was.

import { el, setAttr } from "./hud/dom";

export type Screen =
  /** What index.html shows before a route picks a screen (the set-up's form, visible). */
  | "boot"
  /** Nothing: a review route's code is loading. */
  | "blank"
  | "setup"
  | "trainer"
  /** The trainer's screen with the attempt's summary over it. */
  | "summary"
  | "review"
  | "player";

/** Where each screen may go. */
export const TRANSITIONS: Readonly<Record<Screen, readonly Screen[]>> = {
  boot: ["setup", "blank"],
  blank: ["review", "player"],
  // A session started: this page's, or, for a watcher, the controller's.
  setup: ["trainer"],
  // Another session replaced the one shown; the session ended.
  trainer: ["trainer", "summary"],
  // Another session's end (its start not seen); another session started; "Again" or Esc.
  summary: ["summary", "trainer", "setup"],
  // A review page, or the player, is a page load of its own: it goes nowhere.
  review: [],
  player: [],
};

export const canGo = (from: Screen, to: Screen): boolean => TRANSITIONS[from].includes(to);

/** Whether the live trainer's screen is up, its summary over it or not (it draws and takes keys). */
export const onTrainer = (s: Screen): boolean => s === "trainer" || s === "summary";

/** Shows `to` (the page's elements, or a test's record of them). */
export type ShowScreen = (to: Screen, from: Screen) => void;

export class Screens {
  private screen: Screen = "boot";

  constructor(private readonly show: ShowScreen = showOnPage) {}

  get current(): Screen {
    return this.screen;
  }

  /** Switches to `to`; false, and nothing changes, when the table does not allow it. */
  go(to: Screen): boolean {
    const from = this.screen;
    if (!canGo(from, to)) {
      console.warn(`screens: ${from} cannot go to ${to}`);
      return false;
    }
    this.screen = to;
    this.show(to, from);
    return true;
  }
}

/** The page's elements for each screen: each screen's own shown, the others hidden. */
export function showOnPage(s: Screen): void {
  if (s === "boot") return;
  el("setup").hidden = s !== "setup";
  el("review").hidden = s !== "review";
  const trainer = el("trainer");
  trainer.hidden = !onTrainer(s) && s !== "player";
  setAttr(trainer, "data-mode", s === "player" ? "playback" : null);
  el("player").hidden = s !== "player";
  el("summary").hidden = s !== "summary";
}
