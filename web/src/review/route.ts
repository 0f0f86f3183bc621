//! The review routes (docs/review.md): `/review` the boards, `/review/trainees/{id}` a trainee's
//! page, `/review/sessions` the list, `/review/sessions/{id}` the player, `/review/sign-in`. None of
//! them opens the live socket: they read the HTTP API only.

import { el } from "../hud/dom";

export function start(): void {
  const path = location.pathname.replace(/\/+$/, "");
  for (const a of document.querySelectorAll<HTMLAnchorElement>("#nav a")) {
    if (a.getAttribute("href") === path || (path.startsWith("/review/sessions") && a.getAttribute("href") === "/review/sessions")) a.setAttribute("aria-current", "page");
  }
  el("setup").hidden = true;
  el("mute").hidden = true;
  const player = /^\/review\/sessions\/(\d+)$/.exec(path);
  if (player) {
    void import("../playback/player").then((m) => m.startPlayer(Number(player[1])));
    return;
  }
  void import("./pages").then((m) => m.startPage(path));
}
