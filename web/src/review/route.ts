//! The review routes (docs/review.md): `/review` the boards, `/review/trainees/{id}` a trainee's
//! page, `/review/sessions` the list, `/review/sessions/{id}` the player, `/review/sign-in`. None of
//! them opens the live socket: they read the HTTP API only.

import { el, h } from "../hud/dom";
import type { Screens } from "../screens";

/**
 * The bar for who is signed in: the hub has no trainer and a station no live watching of other
 * stations, so each loses the link it cannot serve; a signed-in instructor gets their name and a
 * sign-out.
 */
export async function bar(): Promise<void> {
  const { fetchMe, signOut } = await import("../net/api");
  const me = await fetchMe().catch(() => null);
  const onHub = me?.kind === "instructor" && me.hub;
  for (const a of document.querySelectorAll<HTMLAnchorElement>("#nav a")) {
    const href = a.getAttribute("href");
    if ((onHub && href === "/") || (me && !onHub && href === "/review/live")) a.remove();
  }
  if (!me || me.kind !== "instructor") return;
  const b = h("button", { type: "button", id: "sign-out" }, `Sign out (${me.instructor.name})`);
  b.addEventListener("click", () => {
    signOut()
      .catch(() => null)
      .finally(() => location.assign("/review/sign-in"));
  });
  el("nav").append(b);
}

/** Starts the route's page (the screens blank while its code loads). */
export function start(screens: Screens): void {
  const path = location.pathname.replace(/\/+$/, "");
  for (const a of document.querySelectorAll<HTMLAnchorElement>("#nav a")) {
    if (a.getAttribute("href") === path || (path.startsWith("/review/sessions") && a.getAttribute("href") === "/review/sessions")) a.setAttribute("aria-current", "page");
  }
  screens.go("blank");
  el("mute").hidden = true;
  if (!path.startsWith("/review/sign-in")) void bar();
  const player = /^\/review\/sessions\/(\d+)$/.exec(path);
  if (player) {
    // The recording and the session's details are fetched while the player's code (three.js)
    // loads and compiles: the first frame needs both.
    performance.mark("tuohy:route");
    const id = Number(player[1]);
    const hooks = { progress: () => {} };
    const loaded = import("../playback/loader").then((m) => m.openRecording(`/api/sessions/${id}/recording`, hooks));
    const detail = import("../net/api").then((m) => m.fetchSession(id));
    loaded.catch(() => {}); // said by the player
    detail.catch(() => {});
    // The page's renderer (three.js's WebGL side, the largest chunk) is fetched and compiled
    // beside the player's code rather than after it: the player's view imports it only once
    // its own code has run. The same module then (a failure is the view's to say).
    if (new URLSearchParams(location.search).get("render") !== "worker") import("../scene/core").catch(() => {});
    void import("../playback/player").then((m) => new m.PlayerApp(id, { loaded, detail, hooks }, screens).start());
    return;
  }
  void import("./pages").then((m) => m.startPage(path, screens));
}
