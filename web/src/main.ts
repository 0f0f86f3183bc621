//! The page's router: the trainer at `/` (its live socket, the set-up and the trainer screen), the
//! review screens and the player under `/review` (no live socket: they only read the HTTP API).
//! Each route's code is its own bundle chunk, loaded on demand. The trainer is one `LiveApp`,
//! built and started here; its `dispose` takes it down again.

import "./style.css";
import { Screens } from "./screens";

const screens = new Screens();
if (location.pathname.startsWith("/review")) {
  void import("./review/route").then((m) => m.start(screens));
} else {
  void import("./live").then(({ LiveApp }) => LiveApp.forPage(location, screens).start());
  // Watching through the hub: the hub's bar, with the instructor's sign-out.
  if (location.pathname.startsWith("/watch/")) void import("./review/route").then((m) => m.bar());
}
