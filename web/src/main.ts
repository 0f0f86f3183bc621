//! The page's router: the trainer at `/` (its live socket, the set-up and the trainer screen), the
//! review screens and the player under `/review` (no live socket: they only read the HTTP API).
//! Each route's code is its own bundle chunk, loaded on demand.

import "./style.css";

if (location.pathname.startsWith("/review")) {
  void import("./review/route").then((m) => m.start());
} else {
  void import("./live");
}
