//! The end-of-attempt summary, from the server's `summary` message: the score (points times the
//! aids' and difficulty's multiplier), how it ended, the challenges completed, failed and missed
//! with their points, the metrics, the aids that were on, the difficulty, the trainee's title and
//! badges, and the session's events. Until the summary arrives it says it is waiting for it; an
//! interrupted session without one says so.

import type { Store } from "../state/store";
import { timeS } from "../state/store";
import { layerStyle } from "../anatomy";
import { aidsOn, challengeRows, checkRows, metricRows, modeLabel, outcomeLabel, points, scoreLine, statusLines } from "../trainer";
import { el, h, setAttr, setText } from "./dom";
import * as fmt from "./format";

/** Fills the summary in (the screens show it: `screens.ts`). */
export function showSummary(store: Store, display: string[]): void {
  const session = store.session;
  const got = store.trainer.summary;
  const sum = got && (!session || got.session === session.id) ? got : null;
  const interrupted = session?.outcome === "interrupted";
  const practice = session?.options.practice ? " · practice: no board, title or learning curve counts it" : "";
  setText(el("s-title"), `Attempt ${session?.id ?? ""}${session ? ` · ${modeLabel(session.mode)}` : ""}${interrupted ? " (interrupted)" : ""}${practice}`);
  const outcome = el("s-outcome");
  const list = el("s-challenges");
  const dl = el("s-metrics");
  if (sum) {
    const s = sum.summary;
    setText(el("s-score"), points(s.score));
    setText(outcome, outcomeLabel(s.outcome));
    setAttr(outcome, "data-outcome", s.outcome);
    setText(el("s-calc"), scoreLine(s));
    const st = statusLines(sum.status);
    setText(el("s-status"), st.title);
    el("s-badges").replaceChildren(...st.badges.map((b) => h("li", {}, b)));
    const rows = challengeRows(s);
    list.replaceChildren(
      ...(rows.length
        ? rows.map((r) => {
            const li = h("li", { "data-status": r.status, "data-challenge": r.id }, r.text);
            if (r.detail) li.append(h("span", { class: "why" }, r.detail));
            return li;
          })
        : [h("li", { class: "muted" }, "No challenges in this mode.")]),
    );
    dl.replaceChildren(...metricRows(s.metrics).flatMap(([k, v]) => [h("dt", {}, k), h("dd", {}, v)]));
    showChecks(checkRows(s.metrics));
    const on = aidsOn(s.aids);
    setText(el("s-aids"), `Visual aids on: ${on.length ? on.join(", ") : "none"}${display.length ? ` (and, not scored: ${display.join(", ")})` : ""}.`);
    const d = s.difficulty;
    setText(
      el("s-difficulty"),
      `Difficulty: ${d.patient.preset} patient, the ${d.interspace} interspace by the ${d.approach ?? "midline"} approach, spine flexion ${d.spine_flexion.toFixed(2)}, ${d.false_lor ? "a false loss of resistance" : "no false loss of resistance"}, blood in the catheter ${Math.round(d.blood_probability * 100)} %${s.blood_in_catheter ? " (it happened)" : ""}.`,
    );
  } else {
    const why = interrupted ? "The session was interrupted; the server sent no summary for it." : "Waiting for the trainer's summary from the server…";
    setText(el("s-score"), "—");
    setText(outcome, interrupted ? "Interrupted" : "");
    setAttr(outcome, "data-outcome", interrupted ? "failed" : null);
    setText(el("s-calc"), why);
    setText(el("s-status"), "—");
    el("s-badges").replaceChildren();
    list.replaceChildren(h("li", { class: "muted" }, why));
    dl.replaceChildren();
    showChecks({ rows: [], more: 0 });
    setText(el("s-aids"), "");
    setText(el("s-difficulty"), "");
  }
  const ev = store.events;
  const started = ev.find((e) => e.kind === "session_started");
  const t0 = started ? timeS(started.time) : session ? timeS(session.started) : 0;
  el("s-events").replaceChildren(
    ...ev
      .filter((e) => e.kind !== "contact" && e.kind !== "exit")
      .slice(-60)
      .map((e) => h("li", { "data-kind": e.kind }, `${fmt.clock(timeS(e.time) - t0)}  ${e.kind.replace(/_/g, " ")}${e.layer ? ` — ${layerStyle(e.layer).label}` : ""}${e.depth_mm > 0 ? `, ${fmt.depth(e.depth_mm)}` : ""}`)),
  );
}

/** The pressure checks' table under the columns, one row each (hidden without any). */
function showChecks({ rows, more }: ReturnType<typeof checkRows>): void {
  el("s-checks-box").hidden = rows.length === 0;
  el("s-checks")
    .querySelector("tbody")
    ?.replaceChildren(
      ...rows.map((c) => {
        const tr = h("tr", { "data-check": String(c.n) });
        tr.append(...[String(c.n), c.at, c.where, c.how, c.held, c.plunger || "—"].map((v) => h("td", {}, v)));
        return tr;
      }),
    );
  setText(el("s-checks-more"), more > 0 ? `and ${more} more` : "");
}
