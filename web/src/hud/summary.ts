//! The end-of-attempt summary: score, challenges done and missed, metrics, the events, and the
//! visual aids that were on. The trainer's (issue 6) score, challenges and metrics when the
//! server sends them; until then, what the events show, said plainly.

import type { Store } from "../state/store";
import { timeS } from "../state/store";
import { layerStyle } from "../anatomy";
import { el, h, setText } from "./dom";
import * as fmt from "./format";

export function showSummary(store: Store, aidsOn: string[]): void {
  const t = store.trainer;
  const session = store.session;
  const interrupted = session?.outcome === "interrupted";
  setText(el("s-title"), interrupted ? `Attempt ${session?.id ?? ""} interrupted` : `Attempt ${session?.id ?? ""} summary`);
  setText(el("s-score"), t.seen ? fmt.score(t.summary?.score ?? t.score) : "— (the server does not score yet)");
  const challenges = t.summary?.challenges ?? t.challenges;
  const list = el("s-challenges");
  if (challenges.length) {
    list.replaceChildren(
      ...challenges.map((c) => {
        const li = h("li", { "data-status": c.status, "data-challenge": c.id }, c.name + (c.points !== null ? ` (${c.points > 0 ? "+" : ""}${c.points})` : ""));
        if (c.detail) li.title = c.detail;
        return li;
      }),
    );
  } else {
    list.replaceChildren(h("li", { class: "muted" }, t.seen ? "No challenges in this attempt." : "Challenges and points come from the trainer on the server, which this server does not run yet."));
  }
  // Metrics: the trainer's, then what the events say.
  const ev = store.events;
  const started = ev.find((e) => e.kind === "session_started");
  const ended = [...ev].reverse().find((e) => e.kind === "session_ended");
  const lor = ev.find((e) => e.kind === "loss_of_resistance");
  const rows: Array<[string, string]> = (t.summary?.metrics ?? []).map((m) => [m.name, m.value]);
  if (started && ended) rows.push(["Duration", fmt.clock(timeS(ended.time) - timeS(started.time))]);
  rows.push(["Deepest", fmt.depth(store.deepest_mm)]);
  rows.push(["Loss of resistance", lor ? `at ${fmt.depth(lor.depth_mm)}` : "not reached"]);
  if (lor && started) rows.push(["Time to the epidural space", fmt.clock(timeS(lor.time) - timeS(started.time))]);
  rows.push(["Dural puncture", ev.some((e) => e.kind === "dural_puncture") ? "yes" : "no"]);
  rows.push(["Bone contacts", String(ev.filter((e) => e.kind === "bone_contact").length)]);
  rows.push(["Pressure checks", String(store.pressureChecks)]);
  const dl = el("s-metrics");
  dl.replaceChildren(...rows.flatMap(([k, v]) => [h("dt", {}, k), h("dd", {}, v)]));
  const t0 = started ? timeS(started.time) : 0;
  el("s-events").replaceChildren(
    ...ev
      .filter((e) => e.kind !== "contact" && e.kind !== "exit")
      .slice(-60)
      .map((e) => h("li", { "data-kind": e.kind }, `${fmt.clock(timeS(e.time) - t0)}  ${e.kind.replace(/_/g, " ")}${e.layer ? ` — ${layerStyle(e.layer).label}` : ""}${e.depth_mm > 0 ? `, ${fmt.depth(e.depth_mm)}` : ""}`)),
  );
  setText(el("s-aids"), aidsOn.length ? `Visual aids on: ${aidsOn.join(", ")}.` : "No visual aids were on.");
  el("summary").hidden = false;
}
