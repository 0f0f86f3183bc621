//! The review pages besides the player (docs/review.md): the boards at `/review`, a trainee's page
//! at `/review/trainees/{id}` (attempts, metric trends and the CUSUM learning curve), the sessions
//! at `/review/sessions`, the instructor's sign-in at `/review/sign-in`. DOM and uPlot; the data
//! comes through `net/api.ts` (a 401 there goes to the sign-in).

import uPlot from "uplot";
import "uplot/dist/uPlot.min.css";
import { el, h, setText } from "../hud/dom";
import { ApiError, createCohort, fetchAgreement, fetchBoard, fetchCohorts, fetchLiveStations, fetchMe, fetchSessionList, fetchTrainee, placeTrainee, signIn, type AttemptMetrics, type CohortChange, type BoardBody, type BoardEntry, type Me, type TraineePage } from "../net/api";
import { badgeLabel, MODES, modeLabel, outcomeLabel, standingRows } from "../trainer";
import type { AttemptOutcome, Badge, Status } from "../net/protocol";
import { cusumLimits, safeNext } from "./cusum";
import { latestOnly } from "./latest";
import { agreementLines, bySession, percent, ratingLine } from "./rating";
import type { Screens } from "../screens";

const DIFFICULTIES = ["guided", "reduced", "unaided"] as const;

const when = (s: number | null | undefined) => (s ? new Date(s * 1000).toLocaleString() : "—");
/** The trend's time axis: the attempts' span, at least a day (one attempt alone spread uPlot's axis over years). */
const timeRange = (xs: number[]): [number, number] => {
  const min = Math.min(...xs);
  const max = Math.max(...xs);
  const pad = Math.max(0, 86400 - (max - min)) / 2 + (max - min) * 0.02;
  return [min - pad, max + pad];
};
const sessionLink = (id: number, text = `session ${id}`) => h("a", { href: `/review/sessions/${id}` }, text);

function field(label: string, input: HTMLElement): HTMLLabelElement {
  const l = h("label", {}, label + " ");
  l.append(input);
  return l;
}

function select(id: string, options: ReadonlyArray<[string, string]>, value: string): HTMLSelectElement {
  const s = h("select", { id });
  for (const [v, t] of options) s.append(h("option", { value: v }, t));
  s.value = value;
  return s;
}

/** A trainee's standing: the title, what the next needs, and the record at each level (`docs/trainer.md`). */
function standingParts(st: Status): HTMLElement[] {
  const next = st.next_title;
  const needs = h("ul", { class: "needs" });
  needs.append(...(next?.needs ?? []).map((n) => h("li", {}, n)));
  const tbl = h("table", { id: "rv-records" });
  const head = h("tr");
  for (const x of ["Level", "Attempts", "CUSUM competence", "Success, last", "Dural punctures / attempt", "Bone contacts / attempt"]) head.append(h("th", {}, x));
  tbl.append(head);
  for (const row of standingRows(st)) {
    const tr = h("tr");
    tr.append(...row.map((c) => h("td", {}, c)));
    tbl.append(tr);
  }
  return [h("p", { id: "rv-title" }, next ? `${st.title}. For ${next.title}:` : `${st.title}, the last title.`), needs, tbl];
}

/** When a roster change was made, in the reader's time. */
const changedAt = (s: number) => new Date(s * 1000).toLocaleString();

/**
 * The trainee's cohort changes, and for an instructor a form that places the trainee in one of
 * their cohorts or a new one (docs/review.md, "Rosters").
 */
async function rosterParts(id: number, current: string, changes: CohortChange[], note: string, reload: (note: string) => void): Promise<HTMLElement[]> {
  const log = h("ul", { id: "rv-cohort-changes" });
  log.append(...changes.map((c) => h("li", {}, `${changedAt(c.at_s)}: ${c.from} → ${c.to}, by ${c.by}`)));
  const parts: HTMLElement[] = [h("h2", {}, "Cohort"), changes.length ? log : h("p", { class: "muted" }, `In ${current} since they first signed in.`)];
  let me: Me;
  try {
    me = await fetchMe();
  } catch {
    return parts;
  }
  if (me.kind !== "instructor") return parts;
  if (me.hub) {
    parts.push(h("p", { id: "rv-place-said", class: "muted" }, "Rosters are kept at each station: place the trainee in a cohort there, and their next attempts reach the hub in it."));
    return parts;
  }
  const NEW = "\u0000new";
  const choice = select("rv-place-cohort", [...me.instructor.cohorts.map((c): [string, string] => [c, c]), [NEW, "A new cohort…"]], current);
  const name = h("input", { id: "rv-new-cohort", maxlength: "64", placeholder: "the new cohort's name", hidden: "" });
  const move = h("button", { id: "rv-place", type: "submit" }, "Place in this cohort");
  const said = h("p", { id: "rv-place-said", role: "status" }, note);
  choice.addEventListener("change", () => (name.hidden = choice.value !== NEW));
  const form = h("form", { class: "filters" });
  form.append(field("Place in", choice), name, move, said);
  form.addEventListener("submit", (e) => {
    e.preventDefault();
    void (async () => {
      try {
        let cohort = choice.value;
        if (cohort === NEW) {
          cohort = name.value.trim();
          await createCohort(cohort);
        }
        const change = await placeTrainee(id, cohort);
        reload(change ? `Placed in ${change.to}.` : `Already in ${cohort}.`);
      } catch (err) {
        setText(said, problem(err));
      }
    })();
  });
  parts.push(form);
  return parts;
}

function problem(e: unknown): string {
  if (e instanceof ApiError) {
    if (e.status === 404) return "Not found, or not within your reach.";
    return e.message;
  }
  return (e as Error).message;
}

export function startPage(path: string, screens: Screens): void {
  const main = el("review");
  screens.go("review");
  setText(el("link"), "Review");
  el("link").setAttribute("data-state", "ok");
  const page = h("div", { class: "page" });
  main.replaceChildren(page);
  const trainee = /^\/review\/trainees\/(\d+)$/.exec(path);
  if (path === "/review") void boards(page);
  else if (trainee) void traineePage(page, Number(trainee[1]));
  else if (path === "/review/sessions") void sessions(page);
  else if (path === "/review/agreement") void agreementPage(page);
  else if (path === "/review/live") void livePage(page);
  else if (path === "/review/sign-in") signInPage(page);
  else page.append(h("p", {}, `There is no review page at ${path}.`));
}

// ---- Live (the hub's) -------------------------------------------------------------------------

/** How often the live list is read again, ms. */
const LIVE_REFRESH_MS = 3000;

/** The attempts running now at the hub's stations within the instructor's grants, each with a link that watches it. */
async function livePage(page: HTMLElement): Promise<void> {
  page.append(h("h1", {}, "Live"), h("p", { class: "muted" }, "Attempts running now at the hub's stations, within your grants. Watching is read-only."));
  const out = h("div", { id: "rv-live" });
  page.append(out);
  const draw = async (): Promise<boolean> => {
    try {
      const list = await fetchLiveStations();
      if (!list.length) {
        out.replaceChildren(h("p", { id: "rv-live-none" }, "No attempt is running within your grants."));
        return true;
      }
      const t = h("table", { id: "rv-live-table" });
      const head = h("tr");
      for (const x of ["Site", "Station", "Trainee", "Cohort", "Mode", "Started", ""]) head.append(h("th", {}, x));
      t.append(head);
      for (const s of list) {
        const tr = h("tr");
        for (const x of [s.site, s.station, s.attempt.trainee, s.attempt.cohort, modeLabel(s.attempt.mode), when(s.attempt.started_at_s)]) tr.append(h("td", {}, x));
        const watch = h("td");
        watch.append(h("a", { href: `/watch/${s.id}`, "data-station": String(s.id) }, "Watch"));
        tr.append(watch);
        t.append(tr);
      }
      out.replaceChildren(t);
      return true;
    } catch (e) {
      out.replaceChildren(h("p", { class: "error" }, e instanceof ApiError && e.status === 404 ? "Live watching is the hub's: a station has none." : problem(e)));
      return false;
    }
  };
  if (await draw()) setInterval(() => void draw(), LIVE_REFRESH_MS);
}

// ---- Boards ----------------------------------------------------------------------------------

async function boards(page: HTMLElement): Promise<void> {
  const q = new URLSearchParams(location.search);
  page.append(h("h1", {}, "Boards"));
  const who = h("p", { class: "muted", id: "rv-who" });
  const mode = select("rv-mode", Object.entries(MODES), q.get("mode") ?? "needle_insertion");
  const difficulty = select("rv-difficulty", DIFFICULTIES.map((d) => [d, d[0]!.toUpperCase() + d.slice(1)]), q.get("difficulty") ?? "guided");
  const period = select("rv-period", [["week", "This week"], ["all", "All time"]], q.get("period") ?? "week");
  const cohort = select("rv-cohort", [], "");
  const filters = h("div", { class: "filters" });
  filters.append(field("Mode", mode), field("Difficulty", difficulty), field("Period", period), field("Cohort", cohort));
  const out = h("div", { id: "rv-board" });
  const downloads = h("p", { class: "muted", id: "rv-export" });
  page.append(who, filters, downloads, out);
  let me: Me | null = null;
  try {
    me = await fetchMe();
    setText(who, me.kind === "instructor" ? `Signed in as ${me.instructor.name} (instructor)` : `${me.trainee.display}, ${me.trainee.cohort}`);
    if (me.kind === "instructor") who.append(" · ", h("a", { href: "/review/agreement", id: "rv-agreement-link" }, "Rating agreement"));
  } catch (e) {
    setText(who, problem(e));
  }
  try {
    const cohorts = await fetchCohorts();
    for (const c of cohorts) cohort.append(h("option", { value: c }, c));
    cohort.value = q.get("cohort") ?? (me?.kind === "trainee" ? me.trainee.cohort : (cohorts[0] ?? ""));
  } catch {
    /* the cohort is the server's default */
  }
  const begin = latestOnly();
  const load = async () => {
    const current = begin();
    const params: Record<string, string> = { mode: mode.value, difficulty: difficulty.value, period: period.value, limit: "10" };
    if (cohort.value) params.cohort = cohort.value;
    history.replaceState(null, "", `/review?${new URLSearchParams(params)}`);
    exportLinks(downloads, me, cohort.value);
    out.replaceChildren(h("p", { class: "muted" }, "Loading…"));
    try {
      const board = await fetchBoard(params);
      if (current()) renderBoard(out, board);
    } catch (e) {
      if (current()) out.replaceChildren(h("p", { class: "error" }, problem(e)));
    }
  };
  for (const s of [mode, difficulty, period, cohort]) s.addEventListener("change", () => void load());
  await load();
}

/** For an instructor, the cohort's study export (docs/exports.md): every attempt as CSV or Parquet. */
function exportLinks(out: HTMLElement, me: Me | null, cohort: string): void {
  out.replaceChildren();
  if (me?.kind !== "instructor" || !cohort) return;
  const link = (format: string, text: string) => h("a", { href: `/api/exports?${new URLSearchParams({ cohort, format })}`, download: "", "data-format": format }, text);
  out.append(`Download ${cohort}'s attempts, a row each: `, link("csv", "CSV"), " · ", link("parquet", "Parquet"));
}

function boardTable(rows: BoardEntry[], caption: string): HTMLTableElement {
  const t = h("table");
  t.append(h("caption", {}, caption));
  const head = h("tr");
  for (const c of ["Rank", "Trainee", "Best score", "Attempts", "Best attempt"]) head.append(h("th", {}, c));
  t.append(head);
  for (const r of rows) {
    const tr = h("tr", { "data-me": String(r.is_me) });
    const name = h("td");
    name.append(h("a", { href: `/review/trainees/${r.trainee_id}` }, r.display), h("span", { class: "muted" }, ` · ${r.title}`));
    for (const b of r.badges) name.append(h("span", { class: "badge", title: badgeLabel(b as Badge) }, ` ${badgeLabel(b as Badge)}`));
    const best = h("td");
    best.append(sessionLink(r.best_session_id, "play"));
    tr.append(h("td", {}, String(r.rank)), name, h("td", {}, String(r.best_score)), h("td", {}, String(r.attempts)), best);
    t.append(tr);
  }
  if (!rows.length) {
    const tr = h("tr");
    tr.append(h("td", { colspan: "5", class: "muted" }, "No scored attempts yet."));
    t.append(tr);
  }
  return t;
}

function renderBoard(out: HTMLElement, b: BoardBody): void {
  const parts: HTMLElement[] = [];
  const week = b.period === "week" && b.week_start_s ? ` · the week from ${new Date(b.week_start_s * 1000).toLocaleDateString()}` : "";
  parts.push(h("p", { class: "muted" }, `${modeLabel(b.mode)} · ${b.difficulty} · ${b.cohort}${week} · ${b.entries} on the board`));
  if (b.me) {
    const m = b.me;
    const imp = m.improvement !== null && m.previous_best !== null ? ` (up ${m.improvement} from ${m.previous_best})` : "";
    parts.push(h("p", { id: "rv-me" }, `You: rank ${m.rank}, personal best ${m.best_score}${imp} on ${when(m.personal_best_at_s)}, ${m.attempts} attempts.`));
  }
  if (b.window.length) parts.push(boardTable(b.window, "Around you"));
  parts.push(boardTable(b.top, "Top 10"));
  out.replaceChildren(...parts);
}

// ---- A trainee's page ------------------------------------------------------------------------

/** The trend's choices: the score, or one of an attempt's metrics (the generated `AttemptMetrics`). */
const METRICS: Array<["score" | keyof AttemptMetrics, string]> = [
  ["score", "Score"],
  ["time_to_epidural_s", "Time to the epidural space, s"],
  ["overshoot_mm", "Overshoot, mm"],
  ["redirections", "Redirections"],
  ["vertical_deviation_deg", "Vertical deviation, °"],
  ["horizontal_deviation_deg", "Horizontal deviation, °"],
  ["pressure_checks", "Pressure checks"],
  ["bone_contacts", "Bone contacts"],
];

async function traineePage(page: HTMLElement, id: number): Promise<void> {
  const q = new URLSearchParams(location.search);
  const title = h("h1", {}, "Trainee");
  const facts = h("p", { class: "muted" });
  const p0 = h("input", { id: "rv-p0", type: "number", step: "0.01", min: "0.01", max: "0.98", value: q.get("p0") ?? "0.2" });
  const p1 = h("input", { id: "rv-p1", type: "number", step: "0.01", min: "0.02", max: "0.99", value: q.get("p1") ?? "0.35" });
  const metric = select("rv-metric", METRICS, "score");
  const filters = h("div", { class: "filters" });
  filters.append(field("Acceptable failure rate p0", p0), field("Unacceptable p1", p1), field("Trend", metric));
  const err = h("p", { id: "rv-error", class: "error", role: "alert" });
  const trend = h("div", { class: "chart", id: "rv-trend" });
  const cusum = h("div", { class: "chart", id: "rv-cusum" });
  const verdict = h("p", { id: "rv-verdict" });
  const list = h("div");
  const standing = h("div", { id: "rv-standing" });
  const roster = h("div", { id: "rv-roster" });
  // What the last placement said, kept across the reload that shows it.
  let rosterNote = "";
  page.append(title, facts, standing, roster, filters, err, h("h2", {}, "Trend over attempts"), trend, h("h2", {}, "CUSUM learning curve"), verdict, cusum, h("h2", {}, "Attempts"), list);
  let data: TraineePage | null = null;
  const charts: uPlot[] = [];
  const draw = () => {
    for (const c of charts.splice(0)) c.destroy();
    if (!data) return;
    const d = data;
    // Attempts over time: each at its start (uPlot's time axis, seconds).
    const xs = d.attempts.map((a) => a.started_at_s);
    const key = METRICS.find(([k]) => k === metric.value)?.[0] ?? "score";
    const ys = d.attempts.map((a) => {
      const v = key === "score" ? a.score : a.metrics[key];
      return typeof v === "number" ? v : null;
    });
    const width = Math.max(320, page.clientWidth);
    const label = METRICS.find(([k]) => k === key)?.[1] ?? key;
    charts.push(new uPlot({ width, height: 220, legend: { show: false }, scales: { x: { time: true, auto: false, range: timeRange(xs) } }, axes: [{ stroke: "#8b949e" }, { stroke: "#8b949e", label }], series: [{}, { stroke: "#58a6ff", width: 2, points: { show: true, size: 6 } }] }, [xs, ys as number[]], trend));
    const c = d.cusum;
    // The server's limits; the page's own when it sends none.
    const own = cusumLimits(c);
    const lim = { h0: Number.isFinite(c.h0) ? c.h0 : own.h0, h1: Number.isFinite(c.h1) ? c.h1 : own.h1 };
    const values = [0, ...c.values];
    const cx = values.map((_, i) => i);
    const competent = c.competent_at;
    charts.push(
      new uPlot(
        {
          width,
          height: 260,
          legend: { show: true },
          scales: { x: { time: false } },
          axes: [{ stroke: "#8b949e", label: "attempt" }, { stroke: "#8b949e", label: "CUSUM" }],
          series: [
            {},
            { label: "CUSUM", stroke: "#f0f6fc", width: 2 },
            { label: `h1 = ${lim.h1.toFixed(2)} (unacceptable)`, stroke: "#f85149", dash: [6, 4], points: { show: false } },
            { label: `−h0 = ${(-lim.h0).toFixed(2)} (competent)`, stroke: "#3fb950", dash: [6, 4], points: { show: false } },
          ],
          hooks: {
            draw: [
              (u) => {
                if (competent === null) return;
                const x = u.valToPos(competent, "x", true);
                const y = u.valToPos(values[competent] ?? 0, "y", true);
                u.ctx.save();
                u.ctx.fillStyle = "#3fb950";
                u.ctx.beginPath();
                u.ctx.arc(x, y, 6, 0, 2 * Math.PI);
                u.ctx.fill();
                u.ctx.restore();
              },
            ],
          },
        },
        [cx, values, cx.map(() => lim.h1), cx.map(() => -lim.h0)],
        cusum,
      ),
    );
  };
  const begin = latestOnly();
  const load = async () => {
    const current = begin();
    setText(err, "");
    const a = Number(p0.value);
    const b = Number(p1.value);
    if (!(a > 0 && a < b && b < 1)) {
      setText(err, "p0 and p1 must satisfy 0 < p0 < p1 < 1.");
      return;
    }
    history.replaceState(null, "", `/review/trainees/${id}?p0=${a}&p1=${b}`);
    let answer: TraineePage;
    try {
      answer = await fetchTrainee(id, { p0: String(a), p1: String(b) });
    } catch (e) {
      if (current()) setText(err, problem(e));
      return;
    }
    if (!current()) return;
    data = answer;
    const t = data.trainee;
    setText(title, t.display);
    setText(facts, `${t.name !== t.display ? `${t.name} · ` : ""}${t.cohort}${data.status ? ` · ${data.status.title}` : ""} · ${data.attempts.length} ${data.attempts.length === 1 ? "attempt" : "attempts"}`);
    standing.replaceChildren(...(data.status ? standingParts(data.status) : []));
    void rosterParts(id, t.cohort, data.cohort_changes, rosterNote, (note) => {
      rosterNote = note;
      void load();
    }).then((parts) => roster.replaceChildren(...parts));
    const c = data.cusum;
    setText(verdict, c.competent_at !== null ? `Competent at attempt ${c.competent_at} (the curve reached −h0).` : c.unacceptable_at !== null ? `The failure rate was unacceptable at attempt ${c.unacceptable_at} (the curve reached h1).` : "Neither limit reached yet.");
    const tbl = h("table", { id: "rv-attempts" });
    const head = h("tr");
    for (const x of ["#", "When", "Mode", "Difficulty", "Score", "Outcome", "Ratings", ""]) head.append(h("th", {}, x));
    tbl.append(head);
    const rated = bySession(data.ratings);
    data.attempts.forEach((r, i) => {
      const tr = h("tr");
      const play = h("td");
      play.append(sessionLink(r.session_id, "play"));
      const ratings = h("td", { class: "ratings" });
      const these = rated.get(r.session_id) ?? [];
      if (these.length) {
        const ul = h("ul");
        for (const x of these) ul.append(h("li", {}, ratingLine(x)));
        ratings.append(ul);
      } else setText(ratings, "—");
      tr.append(h("td", {}, String(i + 1)), h("td", {}, when(r.started_at_s)), h("td", {}, modeLabel(r.mode)), h("td", {}, r.difficulty), h("td", {}, r.score === null ? "—" : String(r.score)), h("td", {}, r.attempt_outcome ? outcomeLabel(r.attempt_outcome as AttemptOutcome) : "—"), ratings, play);
      tbl.append(tr);
    });
    list.replaceChildren(tbl);
    draw();
  };
  p0.addEventListener("change", () => void load());
  p1.addEventListener("change", () => void load());
  metric.addEventListener("change", draw);
  await load();
}

// ---- A cohort's rating agreement -------------------------------------------------------------

async function agreementPage(page: HTMLElement): Promise<void> {
  const q = new URLSearchParams(location.search);
  page.append(h("h1", {}, "Rating agreement"));
  page.append(h("p", { class: "muted" }, "How far the cohort's instructors agree on the attempts two of them rated (the first two ratings of each)."));
  const cohort = select("rv-cohort", [], "");
  const filters = h("div", { class: "filters" });
  filters.append(field("Cohort", cohort));
  const out = h("div", { id: "rv-agreement" });
  page.append(filters, out);
  try {
    const cohorts = await fetchCohorts();
    for (const c of cohorts) cohort.append(h("option", { value: c }, c));
    cohort.value = q.get("cohort") ?? cohorts[0] ?? "";
  } catch (e) {
    out.replaceChildren(h("p", { class: "error" }, problem(e)));
    return;
  }
  const begin = latestOnly();
  const load = async () => {
    const current = begin();
    if (!cohort.value) return out.replaceChildren(h("p", { class: "muted" }, "You have no cohorts."));
    history.replaceState(null, "", `/review/agreement?${new URLSearchParams({ cohort: cohort.value })}`);
    out.replaceChildren(h("p", { class: "muted" }, "Loading…"));
    try {
      const a = await fetchAgreement(cohort.value);
      if (!current()) return;
      const parts: HTMLElement[] = agreementLines(a).map((line) => h("p", {}, line));
      if (a.items.length) {
        const t = h("table", { id: "rv-item-agreement" });
        t.append(h("caption", {}, "Checklist items: how often the two ratings mark an item alike"));
        const head = h("tr");
        for (const x of ["Item", "Attempts", "Agreement"]) head.append(h("th", {}, x));
        t.append(head);
        for (const i of a.items) {
          const tr = h("tr");
          tr.append(h("td", {}, i.item), h("td", {}, String(i.n)), h("td", {}, percent(i.agreement)));
          t.append(tr);
        }
        parts.push(t);
      }
      out.replaceChildren(...parts);
    } catch (e) {
      if (current()) out.replaceChildren(h("p", { class: "error" }, e instanceof ApiError && e.status === 403 ? "Only instructors see their agreement." : problem(e)));
    }
  };
  cohort.addEventListener("change", () => void load());
  await load();
}

// ---- Sessions --------------------------------------------------------------------------------

async function sessions(page: HTMLElement): Promise<void> {
  const q = new URLSearchParams(location.search);
  page.append(h("h1", {}, "Sessions"));
  const trainee = h("input", { id: "rv-trainee", type: "number", min: "1", placeholder: "any", value: q.get("trainee") ?? "" });
  const mode = select("rv-mode", [["", "any"], ...Object.entries(MODES)], q.get("mode") ?? "");
  const outcome = select("rv-outcome", [["", "any"], ["success", "Success"], ["failed", "Failed"], ["dural_puncture", "Dural puncture"], ["ended", "Ended"], ["running", "Running"], ["interrupted", "Interrupted"]], q.get("outcome") ?? "");
  const from = h("input", { id: "rv-from", type: "date", value: q.get("from_date") ?? "" });
  const to = h("input", { id: "rv-to", type: "date", value: q.get("to_date") ?? "" });
  const filters = h("div", { class: "filters" });
  filters.append(field("Trainee id", trainee), field("Mode", mode), field("Outcome", outcome), field("From", from), field("To", to));
  const out = h("div", { id: "rv-sessions" });
  page.append(filters, out);
  const begin = latestOnly();
  const load = async () => {
    const current = begin();
    const params: Record<string, string> = { limit: "100" };
    if (trainee.value) params.trainee = trainee.value;
    if (mode.value) params.mode = mode.value;
    if (outcome.value) params.outcome = outcome.value;
    if (from.value) params.from = String(Date.parse(`${from.value}T00:00:00Z`) / 1000);
    if (to.value) params.to = String(Date.parse(`${to.value}T00:00:00Z`) / 1000 + 86400);
    out.replaceChildren(h("p", { class: "muted" }, "Loading…"));
    try {
      const rows = await fetchSessionList(params);
      if (!current()) return;
      const t = h("table");
      const head = h("tr");
      for (const x of ["Session", "When", "Trainee", "Mode", "Difficulty", "Outcome", "Score", "Comments"]) head.append(h("th", {}, x));
      t.append(head);
      for (const r of rows) {
        const tr = h("tr");
        const link = h("td");
        link.append(sessionLink(r.id, `${r.id}${r.reference ? " ★" : ""}`));
        const who = h("td");
        who.append(r.trainee_id ? h("a", { href: `/review/trainees/${r.trainee_id}` }, r.display ?? r.trainee) : document.createTextNode(r.display ?? r.trainee));
        const oc = r.attempt_outcome ? outcomeLabel(r.attempt_outcome as AttemptOutcome) : r.outcome;
        tr.append(link, h("td", {}, when(r.started_at_s)), who, h("td", {}, modeLabel(r.mode)), h("td", {}, r.difficulty ?? "—"), h("td", {}, oc), h("td", {}, r.score === null || r.score === undefined ? "—" : String(r.score)), h("td", {}, String(r.comments ?? 0)));
        t.append(tr);
      }
      out.replaceChildren(rows.length ? t : h("p", { class: "muted" }, "No sessions match."));
    } catch (e) {
      if (current()) out.replaceChildren(h("p", { class: "error" }, problem(e)));
    }
  };
  for (const i of [trainee, mode, outcome, from, to]) i.addEventListener("change", () => void load());
  await load();
}

// ---- Sign-in ---------------------------------------------------------------------------------

function signInPage(page: HTMLElement): void {
  const next = safeNext(new URLSearchParams(location.search).get("next"));
  const name = h("input", { id: "si-name", autocomplete: "username", required: "" });
  const password = h("input", { id: "si-password", type: "password", autocomplete: "current-password", required: "" });
  const msg = h("p", { id: "si-error", class: "error", role: "alert" });
  const submit = h("button", { type: "submit", class: "primary", id: "si-submit" }, "Sign in");
  const form = h("form", { id: "si-form" });
  form.append(h("h1", {}, "Instructor sign-in"), field("Name", name), field("Password", password), submit, msg);
  page.append(form);
  form.addEventListener("submit", (e) => {
    e.preventDefault();
    setText(msg, "");
    submit.disabled = true;
    signIn(name.value.trim(), password.value)
      .then(() => location.assign(next))
      .catch((err: unknown) => {
        if (err instanceof ApiError && err.status === 401) setText(msg, "That name and password do not match an instructor.");
        else if (err instanceof ApiError && err.status === 429) setText(msg, `Too many failed sign-ins: try again in ${err.retryAfter_s ?? "a few"} seconds.`);
        else setText(msg, problem(err));
      })
      .finally(() => (submit.disabled = false));
  });
}
