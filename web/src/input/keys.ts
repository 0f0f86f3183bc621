//! The trainer's keys and buttons as commands: the instruments by key, the actions by key, and
//! the message each action sends. Plain data: the page binds the keys.

import type { ClientMessage, Tool } from "../net/protocol";

/** Tools by key (e.code: the digits whatever Shift does). */
export const TOOL_KEYS: Record<string, Tool> = { Digit3: "tuohy", Digit4: "anaesthetic_syringe", Digit5: "swab", Digit6: "palpation", Digit7: "catheter" };
export type Act = "mark" | "bevel-" | "bevel+" | "cath+" | "cath-" | "remove" | "fix";
export const ACTION_KEYS: Record<string, Act> = { m: "mark", q: "bevel-", e: "bevel+", a: "cath+", z: "cath-", x: "remove", f: "fix" };

export function action(a: Act, fine: boolean): ClientMessage {
  switch (a) {
    case "mark":
      return { type: "mark" };
    case "bevel-":
      return { type: "rotate_bevel", deg: fine ? -15 : -90 };
    case "bevel+":
      return { type: "rotate_bevel", deg: fine ? 15 : 90 };
    case "cath+":
      return { type: "advance_catheter", mm: fine ? 1 : 5 };
    case "cath-":
      return { type: "withdraw_catheter", mm: fine ? 1 : 5 };
    case "remove":
      return { type: "remove_needle" };
    case "fix":
      return { type: "fix_catheter" };
  }
}
